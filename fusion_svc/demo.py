"""``fusion-svc demo``: the whole set on the simulated testbed, a scripted reference, a report.

Runs ``up --sim`` in real time (this process is the supervisor), records every frame of every
pipe from the taps plus the sim's true state, and scripts the reference through central: rest,
a 10 mm raise (head 10 mm closer to the camera), hold, and return (central's script clock:
seconds since its first fused estimate, a few seconds after the start). The raise waits for the
simulated cameras' warm-up (:data:`WARM_TAUS` time constants of ``sim.warmup_tau_s``, 30 s at
the defaults): a drift both cameras share is not seen by the fusion, so a move made during it
positions the head off by the drift, as a real one would; a clinic warms its cameras up before
the patient is positioned (``docs/decisions.md`` R12 measures both). Then writes
``OUT/report.json``, ``OUT/report.png`` (through :func:`fusion_svc.report_cmd.write_report`, as
``fusion-svc report OUT/run.msgpack`` does) and the recording ``OUT/run.msgpack`` (frames, sim
truth, status samples with each process's CPU and memory); each process's log is in
``OUT/logs/``."""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
from pathlib import Path

from .central.control.base import CONTROLLERS
from .cliargs import add_common
from .config import load_config
from .errors import ConfigError
from .record import Recorder
from .report_cmd import write_report
from .supervisor import Supervisor, default_specs, prepare_fifo_dir

__all__ = ["WARM_TAUS", "add_arguments", "run", "reference_script", "central_args", "warm_up_s"]

log = logging.getLogger(__name__)


#: the raise waits this many of the simulated cameras' warm-up time constants (the drift left:
#: e⁻³ ≈ 5 % of ``sim.warmup_drift_mm``)
WARM_TAUS = 3.0


def warm_up_s(drift_mm: float, tau_s: float) -> float:
    """How long the demo lets the simulated cameras warm up before the raise, s (0 without a
    drift)."""
    return WARM_TAUS * tau_s if drift_mm else 0.0


def reference_script(duration_s: float, *, raise_mm: float = 10.0, warm_s: float = 0.0) -> str:
    """Central's ``--ref-script``: the raise at a third of the run or after ``warm_s`` s,
    whichever is later (but by half the run at the latest), the return half-way from the raise
    to the end."""
    t1 = min(max(duration_s / 3, warm_s), duration_s / 2)
    t2 = t1 + (duration_s - t1) / 2
    return f"{t1:.1f}:{-raise_mm:g},{t2:.1f}:0"


def central_args(
    rest_mm: float,
    duration_s: float,
    *,
    raise_mm: float = 10.0,
    controller: str | None = None,
    warm_s: float = 0.0,
) -> tuple[str, ...]:
    """Central's arguments in the demo: the reference at the sim's rest depth, the script of
    :func:`reference_script`, and ``--controller`` when one is chosen."""
    ref = (
        "--ref-mm",
        f"{rest_mm:g}",
        "--ref-script",
        reference_script(duration_s, raise_mm=raise_mm, warm_s=warm_s),
    )
    return ref + (("--controller", controller) if controller else ())


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = "report.json: every key with its unit in docs/report.md (in the repository)"
    add_common(p)
    p.set_defaults(fifo_dir=None)
    p.add_argument(
        "--duration",
        type=float,
        default=80.0,
        metavar="S",
        help="length of the run, s (default 80; at least 15: the raise waits for the simulated "
        "cameras' warm-up, 30 s at the defaults, or half the run in a shorter one, whose "
        "figures then include the warm-up's drift)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--raise-mm", type=float, default=10.0, help="size of the scripted raise")
    p.add_argument(
        "--controller",
        metavar="NAME",
        default=None,
        choices=CONTROLLERS,
        help=f"central's controller: {', '.join(CONTROLLERS)} (default: central.controller of "
        "the config, lqi)",
    )


def run(args: argparse.Namespace) -> int:
    if not args.duration >= 15:
        raise ConfigError(f"demo: --duration expected >= 15 s, found {args.duration}")
    cfg = load_config(args.config)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    own_fifo = args.fifo_dir is None
    fifo = Path(args.fifo_dir or tempfile.mkdtemp(prefix="fusion-svc-demo-"))
    prepare_fifo_dir(fifo, group=cfg.pipes.group or None)
    rec_path = out / "run.msgpack"
    rec_path.unlink(missing_ok=True)
    recorder = Recorder(fifo, rec_path).start()
    specs = default_specs(
        str(fifo),
        config=args.config,
        sim=True,
        central_args=central_args(
            cfg.sim.rest_mm,
            args.duration,
            raise_mm=args.raise_mm,
            controller=args.controller,
            warm_s=warm_up_s(cfg.sim.warmup_drift_mm, cfg.sim.warmup_tau_s),
        ),
    )
    sup = Supervisor(specs, fifo_dir=fifo, duration_s=args.duration, log_dir=out / "logs")
    log.info(
        "demo: %.0f s on the simulated testbed; pipes in %s; writing %s", args.duration, fifo, out
    )
    try:
        code = sup.run()
    finally:
        recorder.stop()
    if recorder.failed is not None:
        log.error("demo: %s", recorder.failed)
    # the same code as `fusion-svc report OUT/run.msgpack`: the figures come from the recording
    # (its status samples included), so that command gives this report again
    report = write_report(
        rec_path,
        out,
        title=f"fusion-svc demo ({args.duration:.0f} s, simulated testbed)",
        exit_code=code,
    )
    if own_fifo:
        shutil.rmtree(fifo, ignore_errors=True)
    print(json.dumps(report, indent=2))
    log.info("demo: wrote %s, %s, %s", out / "report.json", out / "report.png", rec_path)
    return code
