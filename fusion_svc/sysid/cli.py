"""``fusion-svc sysid design|run|fit``: excitation, experiment, estimation.

Examples::

    fusion-svc sysid design --kind uniform --n 6000 --mean 127.5 --amplitude 57.5 \\
        --band 0.2 --seed 1 --out sig.csv
    fusion-svc sysid run --signal sig.csv --ts 0.048 --out exp/ [--plant-only]
    fusion-svc sysid fit --input exp/input.csv --output exp/output.csv --ts 0.048 \\
        --orders 2 4 6 8 --split 0.6 --out fit/

A band of 0.2 Hz puts the power where the bladder responds (its resonance is at 0.054 Hz) and
keeps the head 7 mm inside the travel (``sysid run`` predicts the depth on the sim plant first
and refuses a signal that reaches a stop); at 0.5 Hz the output is half as large for the same
peak current and the order-2 estimate's DC gain is biased by the cameras' coloured noise.

Bad input (a file that is missing, or a line that is not a number) is a
:class:`~fusion_svc.errors.ConfigError` naming the file and line (exit code 78).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .data import read_column, write_column

__all__ = ["add_arguments", "run"]

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..cliargs import add_common
    from .fit import STRUCTURES
    from .multirun import MULTI_STRUCTURES
    from .signals import KINDS, RNG_NAME

    sub = p.add_subparsers(dest="sysid_command", metavar="STEP")
    d = sub.add_parser("design", help="design an excitation signal (CSV, one value a line)")
    d.add_argument("--kind", required=True, choices=KINDS)
    d.add_argument("--n", type=int, help="number of samples")
    d.add_argument("--duration", type=float, help="length in seconds (instead of --n)")
    d.add_argument("--ts", type=float, default=0.048, help="sample period, s (default 0.048)")
    d.add_argument("--mean", type=float, default=127.5, help="operating point, mA")
    d.add_argument(
        "--amplitude", type=float, default=57.5, help="half range (uniform, prbs, sawtooth), mA"
    )
    d.add_argument(
        "--std", type=float, help="gaussian: standard deviation, mA (default amplitude/3)"
    )
    d.add_argument("--seed", type=int, default=0, help=f"seed of the {RNG_NAME} generator")
    d.add_argument("--register", type=int, default=10, help="prbs: shift-register bits")
    d.add_argument("--hold", type=int, default=1, help="prbs: samples each bit is held")
    d.add_argument("--period", type=int, default=400, help="sawtooth: period in samples")
    d.add_argument("--band", type=float, help="low-pass band limit, Hz (default: none)")
    d.add_argument(
        "--clip",
        type=float,
        nargs=2,
        default=(0.0, 190.0),
        metavar=("LOW", "HIGH"),
        help="valve range, mA (default 0 190)",
    )
    d.add_argument("--out", required=True, help="signal CSV; the spectrum PNG goes beside it")
    add_common(d, fifo=False, config=False)

    r = sub.add_parser("run", help="play a signal open loop, record input and fused output")
    r.add_argument("--signal", required=True, help="signal CSV (mA, one value a line)")
    r.add_argument("--ts", type=float, default=0.048, help="sample period, s")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument(
        "--plant-only",
        action="store_true",
        help="step the sim plant directly (true depth + Gaussian noise), no processes",
    )
    r.add_argument(
        "--noise-mm",
        type=float,
        default=None,
        help="plant-only: output noise standard deviation, mm (default 2.75)",
    )
    r.add_argument("--seed", type=int, default=0, help="plant-only: noise seed")
    r.add_argument(
        "--dead-band",
        type=float,
        default=60.0,
        help="plant-only: valve dead band, mA (0 switches it off)",
    )
    r.add_argument(
        "--hardware", action="store_true", help="run on the real testbed (the set without --sim)"
    )
    r.add_argument(
        "--settle",
        type=float,
        default=None,
        help="seconds at the signal's mean (then a ramp to its first "
        "value) before recording (default 60: five time constants of the "
        "bladder and of the cameras' warm-up drift)",
    )
    r.add_argument(
        "--allow-travel-limit",
        action="store_true",
        help="processes: play a signal even if the sim plant predicts that it "
        "drives the head to a travel stop",
    )
    add_common(r, fifo=False, config=False)

    f = sub.add_parser(
        "fit",
        help="estimate ARX/ARMAX/state-space/Hammerstein models, "
        "score them, write table, JSON, plots and model.toml",
    )
    f.add_argument(
        "--input",
        nargs="+",
        help="input CSV (mA); several (with as many --output files): one run each, fitted "
        "together and validated leave-one-run-out",
    )
    f.add_argument("--output", nargs="+", help="output CSV (one per --input)")
    f.add_argument(
        "--runs",
        metavar="DIR",
        help="a folder of closed-loop runs (*_current_mA.csv + *_fused_mm.csv, e.g. "
        "../shared/data/srs2015/closed_loop): fitted together, each run its own offset, "
        "validated leave-one-run-out (instead of --input/--output)",
    )
    f.add_argument(
        "--ts", type=float, help="sample period, s (required, but 1/6 s with --runs by default)"
    )
    f.add_argument(
        "--orders",
        type=int,
        nargs="+",
        default=None,
        help="model orders (default 2 4 6 8; several runs: 1 2 3 4)",
    )
    f.add_argument("--split", type=float, default=0.6, help="estimation fraction (one run)")
    f.add_argument(
        "--structure",
        nargs="+",
        choices=sorted(set(STRUCTURES) | set(MULTI_STRUCTURES)),
        default=None,
        help="structures (default: ss armax arx; several runs: arx armax oe)",
    )
    f.add_argument(
        "--hammerstein-order",
        type=int,
        default=2,
        help="several runs: order of the Hammerstein (dead band + saturation) rows, a grid "
        "of breakpoints (0: none; default 2)",
    )
    f.add_argument(
        "--init-s",
        type=float,
        default=5.0,
        help="several runs: seconds at a left-out run's start that fix its offset for the "
        "second simulation score (default 5)",
    )
    f.add_argument(
        "--doc",
        metavar="PAGE",
        help="several runs: also write the summary (OUT/summary.md) into PAGE, between its "
        "generated-part marker lines (e.g. docs/testbed-model.md)",
    )
    f.add_argument(
        "--noise-logs",
        metavar="DIR",
        help="several runs: the static-target camera logs for the noise floor (default: "
        "sensor_logs/static beside the --runs folder, when there)",
    )
    f.add_argument(
        "--op-current-mA",
        type=float,
        default=None,
        help="several runs: the written model's operating point, mA (default: the median of "
        "the runs' mean current over their second halves)",
    )
    f.add_argument(
        "--op-depth-mm",
        type=float,
        default=None,
        help="several runs: the operating point's depth, mm (default: as --op-current-mA)",
    )
    f.add_argument(
        "--model-ts",
        type=float,
        default=0.048,
        help="several runs: period of the written model.toml, s (resampled; default 0.048, "
        "central's and the sim's)",
    )
    f.add_argument("--detrend", choices=("constant", "linear"), default="constant")
    f.add_argument("--horizon", type=int, help="N4SID block rows (default max(15, 2·order))")
    f.add_argument(
        "--poly-degree",
        type=int,
        default=3,
        help="hammerstein-poly: degree of the input polynomial (default 3)",
    )
    f.add_argument("--y-unit", choices=("mm", "m"), default="mm", help="output file unit")
    f.add_argument("--no-plots", action="store_true")
    f.add_argument("--out", required=True, help="output directory")
    add_common(f, fifo=False, config=False)


def run(args: argparse.Namespace) -> int:
    step = getattr(args, "sysid_command", None)
    if step == "design":
        return _design(args)
    if step == "run":
        return _run(args)
    if step == "fit":
        return _fit(args)
    print("usage: fusion-svc sysid {design,run,fit} ... (see --help)", file=sys.stderr)
    return 2


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _design(args: argparse.Namespace) -> int:
    from .signals import RNG_NAME, SignalSpec, crest_factor, design, power_spectrum

    if (args.n is None) == (args.duration is None):
        raise ConfigError("sysid design: give exactly one of --n SAMPLES or --duration S")
    n = args.n if args.n is not None else int(round(args.duration / args.ts))
    spec = SignalSpec(
        kind=args.kind,
        n=n,
        ts=args.ts,
        mean=args.mean,
        amplitude=args.amplitude,
        std=args.std,
        seed=args.seed,
        register=args.register,
        hold=args.hold,
        period=args.period,
        band_hz=args.band,
        clip=tuple(args.clip),
    )
    x = design(spec)
    out = write_column(args.out, x, fmt="%.4f")
    freq, psd = power_spectrum(x, spec.ts)
    png = out.with_name(out.stem + "_spectrum.png")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(freq[1:], psd[1:])
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD (mA²/Hz)")
    ax.set_title(f"{spec.kind}: {n} samples at Ts = {spec.ts} s", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    clipped = int(np.sum((x <= spec.clip[0]) | (x >= spec.clip[1])))
    print(
        f"{out}: {spec.kind}, {n} samples ({n * spec.ts:.1f} s), {x.min():.2f}..{x.max():.2f}"
        f" mA, mean {x.mean():.2f} mA; crest factor {crest_factor(x):.3f}; "
        f"{clipped} samples at the clip limits; generator {RNG_NAME}, seed {spec.seed}"
    )
    if spec.kind == "prbs":
        print(
            f"MLS: register {spec.register} bits, period {2**spec.register - 1} bits "
            f"× hold {spec.hold} = {(2**spec.register - 1) * spec.hold} samples"
        )
    print(f"power spectrum: {png}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from .run import (
        DEFAULT_SETTLE_S,
        FUSED_NOISE_MM,
        plant_only,
        play_on_testbed,
        predict_travel,
        save_recording,
    )

    u = read_column(args.signal, what="signal")
    if not args.ts > 0.0:
        raise ConfigError(f"--ts: expected > 0 s, found {args.ts}")
    if args.plant_only:
        from ..model import PUBLISHED
        from ..sim.plant import BladderPlant, Valve

        if abs(args.ts - PUBLISHED.ts) > 1e-12:
            raise ConfigError(
                f"--ts {args.ts}: the plant-only rig steps the sim plant at its "
                f"own period {PUBLISHED.ts} s"
            )
        plant = BladderPlant(valve=Valve(dead_band_mA=args.dead_band))
        settle = DEFAULT_SETTLE_S if args.settle is None else args.settle
        rec = plant_only(
            u,
            plant=plant,
            seed=args.seed,
            settle_s=settle,
            noise_std_mm=FUSED_NOISE_MM if args.noise_mm is None else args.noise_mm,
        )
    else:
        if args.noise_mm is not None:
            raise ConfigError(
                "--noise-mm applies to --plant-only only (the sim cameras have their own noise)"
            )
        from ..config import load_config
        from ..sim.plant import BladderPlant, Valve

        settle = DEFAULT_SETTLE_S if args.settle is None else args.settle
        if settle < 0.0:
            raise ConfigError(f"--settle: expected >= 0 s, found {settle}")
        sc = load_config(None).sim
        plant = BladderPlant(
            valve=Valve(sc.dead_band_mA, sc.saturation_mA),
            rest_mm=sc.rest_mm,
            rest_current_mA=sc.rest_current_mA,
            travel_mm=sc.travel_mm,
        )
        pred = predict_travel(u, plant=plant, ts=args.ts, settle_s=settle)
        _say(
            f"predicted head depth (sim plant, noise-free) {pred['min_mm']:.1f}.."
            f"{pred['max_mm']:.1f} mm within travel {pred['limits_mm'][0]:.1f}.."
            f"{pred['limits_mm'][1]:.1f} mm; {pred['samples_at_limit']} samples at a stop"
        )
        if pred["samples_at_limit"] and not args.allow_travel_limit:
            raise ConfigError(
                f"--signal {args.signal}: the sim plant predicts "
                f"{pred['samples_at_limit']} of {u.size} samples at a travel stop "
                f"(not linear data): lower --amplitude or move --mean in sysid "
                f"design, or pass --allow-travel-limit"
            )
        rec = play_on_testbed(u, ts=args.ts, sim=not args.hardware, settle_s=settle, progress=_say)
        rec.meta["predicted_travel"] = pred
        m = rec.meta
        if "replay" in m:
            _say(
                f"rig checks: late commands {m['late_commands']}, late turns {m['late_turns']}, "
                f"watchdog trips {m['watchdog_trips']}, samples at a travel stop "
                f"{m['samples_at_travel_limit']}, true depth vs plant replay rms "
                f"{m['replay']['rms_mm']:.3f} mm (best lag {m['replay']['best_lag']}), "
                f"fused − true std {m['y_minus_truth_std_mm']:.2f} mm"
            )
            if (
                m["late_commands"] > 0.005 * u.size
                or m["watchdog_trips"]
                or m["samples_at_travel_limit"]
            ):
                log.warning(
                    "the recording is not clean open-loop data of the linear plant: see meta.json"
                )
    out = save_recording(args.out, rec, signal_path=str(args.signal))
    print(
        f"{out}: {rec.u.size} samples, input.csv + output.csv ({rec.meta['rig']}); output "
        f"{np.nanmin(rec.y):.2f}..{np.nanmax(rec.y):.2f} mm"
    )
    return 0


def _fit(args: argparse.Namespace) -> int:
    from .fit import STRUCTURES, fit_table
    from .report import write_fit

    if args.runs or (args.input and len(args.input) > 1):
        from .multi_cli import fit_several

        return fit_several(args, say=_say)
    if not args.input or not args.output:
        raise ConfigError("sysid fit: give --input and --output (or --runs DIR)")
    if args.ts is None:
        raise ConfigError("sysid fit: --ts (the sample period, s) is required with --input")
    args.input, args.output = args.input[0], args.output[0]
    args.orders = args.orders or [2, 4, 6, 8]
    args.structure = args.structure or ["ss", "armax", "arx"]
    bad = [x for x in args.structure if x not in STRUCTURES]
    if bad:
        raise ConfigError(
            f"--structure: one run takes some of {', '.join(STRUCTURES)}, found {bad}"
        )
    u = read_column(args.input, what="input")
    y = read_column(args.output, what="output")
    if u.size != y.size:
        n = min(u.size, y.size)
        if abs(u.size - y.size) > 3:
            raise ConfigError(
                f"input {args.input} has {u.size} samples, output {args.output} "
                f"has {y.size}: expected the same number"
            )
        log.warning(
            "input has %d samples and output %d: using the first %d of each", u.size, y.size, n
        )
        u, y = u[:n], y[:n]
    _say(f"fitting {', '.join(args.structure)} × orders {args.orders} on {u.size} samples")
    result = fit_table(
        u,
        y,
        ts=args.ts,
        orders=args.orders,
        split=args.split,
        structures=args.structure,
        detrend_kind=args.detrend,
        horizon=args.horizon,
        poly_degree=args.poly_degree,
        progress=_say,
    )
    source = (
        f"{Path(args.input).name} + {Path(args.output).name}: estimated on rows "
        f"0..{result.n_train - 1} of {u.size}, Ts {args.ts} s, {args.detrend} detrend"
    )
    paths = write_fit(args.out, result, y_unit=args.y_unit, source=source, plots=not args.no_plots)
    print(Path(paths["table"]).read_text(encoding="utf-8"))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
