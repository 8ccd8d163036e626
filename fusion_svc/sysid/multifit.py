"""The several-run identification table: structures × orders, scored leave-one-run-out.

For every structure (:data:`~.multirun.MULTI_STRUCTURES`) and order, and for the Hammerstein
form (``armax``, ``hammerstein_order``, ``n_b = 1``, each dead band × saturation × jump of a
grid), :func:`study` fits all runs at once and then each run left out
(:func:`~.multirun.leave_one_out`), simulating the run left out in two ways: with its offset
from its first ``init_s`` seconds (``fit_sim_init``), and with its offset from the whole run
(``fit_sim``, MATLAB's ``compare`` with an estimated offset: the offset is the run's own
no-flow depth, unknown for a run not fitted), and with the mean of the training runs' offsets
(``fit_sim_train``: nothing of the left-out run's output is used). Only ``fit_sim_init`` and
``fit_sim_train`` are honest predictions of a run not seen; ``fit_sim`` takes one number,
the offset, from the whole run it scores. Parameters are reported with their spread over the
runs: each run fitted alone (``per_run``).

The chosen model is the one with the best median ``fit_sim`` among those a controller and the
simulator can use: stable, minimum phase (``lqi`` inverts the model) and with real positive
poles or complex ones (:func:`to_linear_model` converts to continuous time to resample), ties
to the lower order.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Callable, Sequence

import numpy as np
import scipy.linalg
from scipy.signal import cont2discrete

from ..errors import ConfigError
from ..model import DeadBandSaturation, LinearModel
from .metrics import fit_percent
from .multirun import (
    MULTI_STRUCTURES,
    Run,
    RunModel,
    RunScore,
    fit_runs,
    leave_one_out,
    simulate_run,
)

__all__ = ["DEFAULT_GRID", "study", "usable", "to_linear_model"]

#: the Hammerstein grid: dead bands (mA), saturations (mA), jumps
DEFAULT_GRID = ((0.0, 40.0, 60.0), (165.0, 175.0), (0.0, 1.0))


def usable(m: RunModel) -> bool:
    """Stable, minimum phase, and no pole on the negative real axis."""
    if not m.is_stable():
        return False
    zeros = np.roots(m.b[1:]) if np.count_nonzero(m.b[1:]) > 1 else np.array([])
    p = m.poles()
    neg_real = np.any((np.abs(p.imag) < 1e-9) & (p.real <= 0.0))
    return bool(np.all(np.abs(zeros) < 1.0) and not neg_real)


def _spread(values: Sequence[float]) -> dict:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "min": None, "max": None}
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def _row(
    runs: Sequence[Run],
    structure: str,
    order: int,
    *,
    input_order: int | None,
    nonlinearity: DeadBandSaturation | None,
    init_s: float,
    say: Callable[[str], None],
) -> dict:
    t0 = time.perf_counter()
    kw = {"structure": structure, "nonlinearity": nonlinearity, "input_order": input_order}
    model = fit_runs(runs, order, **kw)
    loo = leave_one_out(runs, order, init_s=None, **kw)
    loo_init = []  # the same left-out models, the offset from the run's first init_s only
    loo_train = []  # ... and the offset the mean of the training runs' offsets
    for run, s in zip(runs, loo, strict=True):
        ok = s.model.is_stable()
        ysim, m0 = simulate_run(s.model, run, init_s=init_s)
        loo_init.append(
            RunScore(run.name, fit_percent(run.y[m0:], ysim[m0:]) if ok else -math.inf, s.model)
        )
        o_train = float(np.mean(list(s.model.offsets_mm.values())))
        ysim, _ = simulate_run(s.model, run, offset_mm=o_train)
        loo_train.append(RunScore(run.name, fit_percent(run.y, ysim) if ok else -math.inf, s.model))
    single = [fit_runs([r], order, **kw) for r in runs]
    fits = [s.fit_sim for s in loo]
    row = {
        "structure": structure if nonlinearity is None else "hammerstein-" + structure,
        "order": order,
        "input_order": input_order or order,
        "model": model.as_dict(),
        "usable": usable(model),
        "fit_sim": {s.run: s.fit_sim for s in loo},
        "fit_sim_median": float(np.median(fits)),
        "fit_sim_init": {s.run: s.fit_sim for s in loo_init},
        "fit_sim_init_median": float(np.median([s.fit_sim for s in loo_init])),
        "fit_sim_train": {s.run: s.fit_sim for s in loo_train},
        "fit_sim_train_median": float(np.median([s.fit_sim for s in loo_train])),
        "loo_dc_gain_mm_per_mA": _spread([s.model.dc_gain_mm_per_mA for s in loo]),
        "per_run": {
            r.name: {"dc_gain_mm_per_mA": m.dc_gain_mm_per_mA, "time_constant_s": m.time_constant_s}
            for r, m in zip(runs, single, strict=True)
        },
        "per_run_dc_gain_mm_per_mA": _spread([m.dc_gain_mm_per_mA for m in single]),
        "per_run_time_constant_s": _spread([m.time_constant_s for m in single]),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    say(
        f"{row['structure']:<18} n={order} nb={row['input_order']}: gain "
        f"{model.dc_gain_mm_per_mA:+.3f} mm/mA, τ {model.time_constant_s:5.1f} s; "
        f"leave-one-out sim fit median {row['fit_sim_median']:6.1f} % "
        f"(offset from the first {init_s:g} s: {row['fit_sim_init_median']:6.1f} %, "
        f"from the training runs: {row['fit_sim_train_median']:6.1f} %) "
        f"({row['seconds']} s)"
    )
    return row


def study(
    runs: Sequence[Run],
    *,
    orders: Sequence[int] = (1, 2, 3, 4),
    structures: Sequence[str] = MULTI_STRUCTURES,
    hammerstein_order: int | None = 2,
    grid: tuple[Sequence[float], Sequence[float], Sequence[float]] = DEFAULT_GRID,
    init_s: float = 5.0,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """The table of the module docstring as a JSON-able dict (``rows``, ``chosen`` index)."""
    say = progress or (lambda line: None)
    bad = [s for s in structures if s not in MULTI_STRUCTURES]
    if bad:
        raise ConfigError(
            f"--structure: expected some of {', '.join(MULTI_STRUCTURES)}, found {bad}"
        )
    if len(runs) < 2:
        raise ConfigError(f"sysid fit: leave-one-run-out needs 2 runs or more, found {len(runs)}")
    rows = []
    total = len(structures) * len(orders)
    for i, (structure, n) in enumerate(itertools.product(structures, orders), start=1):
        say(f"[{i}/{total}] {structure} order {n} ...")
        rows.append(
            _row(runs, structure, n, input_order=None, nonlinearity=None, init_s=init_s, say=say)
        )
    if hammerstein_order:
        pts = [(d, s, j) for d, s, j in itertools.product(*grid) if not (d == 0.0 and j == 1.0)]
        for i, (d, s, j) in enumerate(pts, start=1):
            say(f"[hammerstein {i}/{len(pts)}] dead band {d:g} mA, saturation {s:g} mA, jump {j:g}")
            rows.append(
                _row(
                    runs,
                    "armax",
                    hammerstein_order,
                    input_order=1,
                    nonlinearity=DeadBandSaturation(d, s, j),
                    init_s=init_s,
                    say=say,
                )
            )
    pool = [i for i, r in enumerate(rows) if r["usable"]] or list(range(len(rows)))
    chosen = max(pool, key=lambda i: (round(rows[i]["fit_sim_median"], 3), -rows[i]["order"]))
    return {
        "runs": [{"name": r.name, "samples": int(r.u.size), "ts": r.ts} for r in runs],
        "init_s": init_s,
        "rows": rows,
        "chosen": chosen,
    }


def _to_continuous(A: np.ndarray, B: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    M[n, n] = 1.0
    L = scipy.linalg.logm(M) / ts
    if np.max(np.abs(L.imag)) > 1e-9:
        raise ConfigError("model: a pole on the negative real axis has no continuous-time form")
    L = L.real
    return L[:n, :n], L[:n, n:]


def to_linear_model(
    m: RunModel,
    *,
    ts: float,
    op_current_mA: float,
    op_depth_mm: float,
    source: str,
) -> LinearModel:
    """``m`` as a :class:`LinearModel` at period ``ts`` (s), about an operating point.

    Observer canonical form of ``B/A`` (input the flow-equivalent current in mA; state and y
    in metres, ``C = [1, 0, …]``, as the published model, so that central's estimator noise
    ``lqi_kf_q_mm2``, per state, means the same for both); resampled to ``ts`` under a
    zero-order hold (the continuous-time model behind ``m.ts``). ``u_offset_mA`` is
    ``op_current_mA`` and ``y_offset`` is ``op_depth_mm`` in metres, so ``(u, y)`` are
    deviations from that point. The input map ``f`` is left out: between its dead band and its
    saturation its slope is 1, so about an operating point there the current's deviation is
    the flow's and the linear model is what a controller needs; the simulator takes ``f`` from
    its own keys (``sim.dead_band_mA``, ``saturation_mA``, ``valve_jump``).
    """
    n = m.order
    a = m.a[1:]
    b = np.zeros(n)
    b[: m.b.size - 1] = m.b[1:]
    A = np.zeros((n, n))
    A[:, 0] = -a
    A[: n - 1, 1:] = np.eye(n - 1)
    B = 1e-3 * b.reshape(n, 1)  # m per mA: the state in metres, as the published model's
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    if abs(ts - m.ts) > 1e-12:
        Ac, Bc = _to_continuous(A, B, m.ts)
        A, B, *_ = cont2discrete((Ac, Bc, C, np.zeros((1, 1))), ts, method="zoh")
    return LinearModel(
        A=np.asarray(A, dtype=float),
        B=np.asarray(B, dtype=float),
        C=C,
        ts=float(ts),
        u_offset_mA=float(op_current_mA),
        y_offset_m=op_depth_mm / 1000.0,
        source=source,
    )
