"""System identification: excitation design, estimation, metrics, reports.

The pipeline, one module per step::

    signals.py      excitation signals (uniform / gaussian / PRBS-MLS / sawtooth), crest factor
    run.py          play a signal open loop (sim plant or the process set), record u and y
    data.py         one-number-a-line CSV files in and out; detrend; split
    arx.py          ARX by linear least squares
    armax.py        ARMAX by prediction-error minimisation
    ss.py           innovations state space: canonical form, N4SID, Hankel singular values
    hammerstein.py  static input nonlinearity + linear part, fitted jointly
    metrics.py      MSE, MATLAB fit %, Akaike FPE; one-step prediction and simulation
    fit.py          the table: every structure × order, on training and test data
    report.py       table.md, fit.json, plots, model.toml
    cli.py          ``fusion-svc sysid design|run|fit``
"""
