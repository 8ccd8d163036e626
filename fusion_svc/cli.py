"""``fusion-svc``: the command line. Start here to follow the code.

Each sub-command lives in the module named in :data:`COMMANDS`; that module has
``add_arguments(parser)`` (the shared options come from :mod:`fusion_svc.cliargs`) and
``run(args) -> int``. This file only dispatches, and it is the one place that turns an exception
into a log line and an exit code (STYLE rule 9):

- :class:`~fusion_svc.errors.ConfigError` / :class:`~fusion_svc.errors.PipeError` → exit 78
  (bad configuration: the supervisor does not restart such a process);
- :class:`~fusion_svc.errors.DeviceError` → exit 1 (may be restarted with backoff);
- Ctrl-C → 130.

The data flow, and where each step lives::

    tracker   fusion_svc/local_tracker/loop.py   capture → detect → depth → local KF → pipe
    central   fusion_svc/central/loop.py         pipes → fuse → LQG → command pipe
    actuator  fusion_svc/actuator/loop.py        command pipe → watchdog → valves (sim | myRIO)
    up        fusion_svc/supervisor.py           starts and restarts the four processes
    demo      fusion_svc/demo.py                 up --sim + scripted reference + report
    setpoint  fusion_svc/setpoint_cmd.py         an operator's set-point → setpoint pipe → central
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from .errors import EXIT_CONFIG, EXIT_FAILURE, ConfigError, DeviceError, PipeError

__all__ = ["COMMANDS", "main", "build_parser"]

log = logging.getLogger("fusion_svc")

#: sub-command → (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("fusion_svc.supervisor", "start the whole set (actuator, central, both trackers)"),
    "demo": (
        "fusion_svc.demo",
        "run the set on the simulated testbed with a scripted reference and write a report",
    ),
    "tracker": ("fusion_svc.local_tracker.loop", "run one camera's tracker process"),
    "central": ("fusion_svc.central.loop", "run the fusion + LQG control process"),
    "actuator": ("fusion_svc.actuator.loop", "run the valve actuator process"),
    "status": (
        "fusion_svc.status_cmd",
        "show each process (pid, state, CPU, memory, uptime, restarts) and the loop "
        "(fused depth, set-point, command, beam hold, cameras)",
    ),
    "tap": ("fusion_svc.record", "print the frames flowing through a pipe, without stealing them"),
    "decode": ("fusion_svc.record", "print a msgpack frame stream (file or -) as JSON lines"),
    "record": ("fusion_svc.record", "record every frame seen on the taps to a file"),
    "replay": ("fusion_svc.record", "write a recording's frames back onto pipes"),
    "export": (
        "fusion_svc.export",
        "export a recording to CSV files, a MATLAB .mat file or Parquet files",
    ),
    "report": (
        "fusion_svc.report_cmd",
        "report.json + report.png (figures and picture) from any recording",
    ),
    "calibrate": (
        "fusion_svc.local_tracker.calibrate",
        "fit the Xbox→v2 depth mapping from a recording and write it to a config",
    ),
    "sim": ("fusion_svc.sim.cli", "simulated-testbed tools (dump-fakenect)"),
    "sysid": ("fusion_svc.sysid.cli", "system identification: design, run, fit"),
    "bench": ("fusion_svc.bench", "benchmarks that write JSON"),
    "check-config": (
        "fusion_svc.check_config",
        "validate the whole configuration (every process's start-up checks) without starting",
    ),
    "setpoint": (
        "fusion_svc.setpoint_cmd",
        "ask central for a new set-point (absolute MM, or --by ±MM), through the setpoint pipe",
    ),
    "estop": ("fusion_svc.estop_cmd", "e-stop: hold (or --vent) the valves until --clear"),
    "beam": (
        "fusion_svc.beam_cmd",
        "the reference interlock: follow the beam permit, exit 1 when it is lost",
    ),
    "console": (
        "fusion_svc.console.command",
        "serve the live operator page and /metrics (reads the taps; acts through the CLI)",
    ),
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fusion-svc", description="Vision-guided soft-robot head positioning."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    # import only the chosen command's module: `--help` stays fast, and one broken optional
    # dependency does not take the other commands down
    wanted = next((a for a in argv if a in COMMANDS), None)
    for name, (module, helptext) in COMMANDS.items():
        p = sub.add_parser(name, help=helptext, description=helptext)
        if name == wanted:
            mod = importlib.import_module(module)
            mod.add_arguments(p, name) if _takes_name(mod) else mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def _takes_name(mod: object) -> bool:
    import inspect

    return len(inspect.signature(mod.add_arguments).parameters) >= 2  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    if not logging.getLogger().handlers:
        from .proc import setup_logging

        setup_logging(args.command, verbose=getattr(args, "verbose", False))
    try:
        return int(args._run(args) or 0)
    except (ConfigError, PipeError) as exc:
        log.error("%s", exc)
        return EXIT_CONFIG
    except DeviceError as exc:
        log.error("%s", exc)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        return 130
