"""``fusion-svc check-config``: validate the whole configuration before anything starts.

A bad setting used to be found by the process that reads it, seconds after the others had
started (``central.fusion = "naiv"``: 5 s after the trackers and the actuator). :func:`check`
does, in one place and without opening a device or a pipe, every start-up check of every
process of the set:

- the TOML file: unknown keys (with the closest known one: "did you mean …?"), wrong types,
  out-of-range values (:func:`~fusion_svc.config.load_config`);
- central: its components built as ``fusion-svc central`` builds them
  (:func:`~fusion_svc.central.build.build_core`: fusion method, controller, model file,
  set-point limits, ``--central-arg`` options);
- actuator: the backend (``myrio`` needs ``actuator.myrio_host``; ``sim`` needs
  ``actuator.ts_s`` equal to the plant's period) and the valve model file;
- each tracker: its capture source spec, the camera library that source needs (imported, not
  opened), a recording's path, and the cascade backend (``tracker.detector``);
- ``pipes.group``: an existing group.

``fusion-svc up`` runs it before starting anything, and each systemd unit runs
``fusion-svc check-config --only NAME`` as ``ExecStartPre=``. A problem is a
:class:`~fusion_svc.errors.ConfigError` (exit 78): the message names the setting, the expected
and the found value, and what to do.
"""

from __future__ import annotations

import argparse
import difflib
import grp
import logging
import math
from dataclasses import dataclass
from pathlib import Path

from .cliargs import add_common
from .config import SENSORS, Config, load_config
from .errors import ConfigError

__all__ = [
    "PROCESSES",
    "Checked",
    "parse_sources",
    "default_sources",
    "check",
    "add_set_arguments",
    "add_arguments",
    "run",
]

log = logging.getLogger(__name__)

#: the processes of the set, by status name
PROCESSES = ("actuator", "central", *(f"tracker.{s}" for s in SENSORS))
#: what a real-hardware configuration starts from
_TESTBED_CONFIG = "config/testbed.toml"


@dataclass(frozen=True, slots=True)
class Checked:
    """What :func:`check` found good. config : the validated configuration; lines : one
    human-readable line per process checked."""

    config: Config
    lines: tuple[str, ...]


def default_sources(*, sim: bool) -> dict[str, str]:
    """Each tracker's capture source under ``up``: the simulator with ``--sim``, else the
    camera library of its sensor."""
    return {"xbox360": "sim" if sim else "freenect", "kinect_v2": "sim" if sim else "freenect2"}


def parse_sources(items: list[str]) -> dict[str, str]:
    """``["SENSOR=SPEC", …]`` (``--source``, repeatable) → ``{sensor: spec}``."""
    out = {}
    for it in items:
        sensor, sep, spec = it.partition("=")
        if not sep or sensor not in SENSORS or not spec:
            raise ConfigError(
                f"--source: expected SENSOR=SPEC with SENSOR in {SENSORS}, found {it!r}"
            )
        out[sensor] = spec
    return out


def _suggest(found: str, known: list[str] | tuple[str, ...]) -> str:
    close = difflib.get_close_matches(found, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_central(cfg: Config, central_args: tuple[str, ...]) -> str:
    from .central import loop as central_loop
    from .central.build import build_core
    from .central.fusion import METHODS

    p = argparse.ArgumentParser(prog="fusion-svc central", add_help=False, exit_on_error=False)
    central_loop.add_arguments(p)
    try:
        a, extra = p.parse_known_args(list(central_args))
    except argparse.ArgumentError as exc:
        raise ConfigError(f"--central-arg: {exc}") from None
    if extra:
        raise ConfigError(f"--central-arg: central does not take {' '.join(extra)!r}")
    fusion = a.fusion or cfg.central.fusion
    if fusion not in METHODS:
        where = "--fusion" if a.fusion else "central.fusion"
        raise ConfigError(
            f"{where}: expected one of {', '.join(METHODS)}, found {fusion!r}"
            + _suggest(fusion, tuple(METHODS))
        )
    core = build_core(
        cfg,
        fusion=a.fusion,
        ref_mm=a.ref_mm,
        ref_script=a.ref_script,
        model_path=a.model,
        controller=a.controller,
    )
    return f"central: fusion {fusion}, controller {type(core.controller).__name__}"


def _check_actuator(cfg: Config, backend: str, config_path: str | None) -> str:
    from .actuator.loop import valve_inverse
    from .model import PUBLISHED

    if backend == "myrio" and not cfg.actuator.myrio_host:
        where = f"in {config_path}" if config_path else "(no --config: the built-in defaults)"
        raise ConfigError(
            "actuator.myrio_host: expected the myRIO agent's address, found '' "
            f"{where}. For the simulated testbed use `fusion-svc up --sim`; for the real "
            f"one copy {_TESTBED_CONFIG}, set [actuator] myrio_host there and pass it with "
            "--config FILE"
        )
    if backend == "myrio":  # the shared key: present, 0600, this user's (docs/myrio-agent.md)
        from .actuator.myrio_wire import load_key

        try:
            load_key(cfg.actuator.myrio_key_file)
        except ConfigError as exc:
            raise ConfigError(f"actuator.myrio_key_file: {exc}") from None
    if backend == "sim" and not math.isclose(PUBLISHED.ts, cfg.actuator.ts_s, rel_tol=1e-6):
        raise ConfigError(
            f"actuator.ts_s = {cfg.actuator.ts_s:g} s: expected the sim plant's period "
            f"{PUBLISHED.ts:g} s"
        )
    valve_inverse(cfg.actuator.model)
    where = f"{cfg.actuator.myrio_host}:{cfg.actuator.myrio_port}" if backend == "myrio" else ""
    return f"actuator: backend {backend}{' ' + where if where else ''}"


def _check_tracker(cfg: Config, sensor: str, spec: str) -> str:
    from .local_tracker.capture import SOURCES

    name, sep, arg = spec.partition(":")
    if name not in SOURCES:
        raise ConfigError(
            f"--source {sensor}={spec}: expected one of {', '.join(SOURCES)}, found {name!r}"
            + _suggest(name, tuple(SOURCES))
        )
    if name == "freenect":
        from .local_tracker import capture_freenect

        capture_freenect.load_binding()
    elif name == "freenect2":
        from .local_tracker import capture_freenect2

        capture_freenect2.load_binding()
    elif name in ("replay", "depth-log") and not (sep and Path(arg).exists()):
        raise ConfigError(
            f"--source {sensor}={spec}: expected {name}:PATH of an existing recording, "
            f"found {arg or 'no path'!r}"
        )
    return f"tracker.{sensor}: source {spec}"


def _check_detector(cfg: Config) -> None:
    if cfg.tracker.detector == "cpu":
        return
    from .local_tracker.backends import make_backend

    make_backend(cfg.tracker.detector)


def check(
    config_path: str | None,
    *,
    sim: bool = False,
    sources: dict[str, str] | None = None,
    backend: str | None = None,
    central_args: tuple[str, ...] = (),
    only: tuple[str, ...] = PROCESSES,
) -> Checked:
    """Every start-up check of the processes in ``only`` (see the module docstring).

    Parameters
    ----------
    config_path : the TOML file (None: the defaults)
    sim : the simulated testbed (``up --sim``): sim cameras, sim plant
    sources : capture source per sensor, overriding the default of ``sim``
    backend : the actuator's backend (None: ``sim`` with ``sim``, else ``myrio``, as ``up``)
    central_args : extra arguments for central (``up --central-arg``)
    only : the processes to check (names of :data:`PROCESSES`)

    Raises
    ------
    ConfigError
        The first problem found, naming the setting, the expected and the found value.
    """
    for n in only:
        if n not in PROCESSES:
            raise ConfigError(
                f"--only: expected one of {', '.join(PROCESSES)}, found {n!r}"
                + _suggest(n, PROCESSES)
            )
    cfg = load_config(config_path)
    lines = [f"config: {config_path or 'built-in defaults'}"]
    if cfg.pipes.group:
        try:
            grp.getgrnam(cfg.pipes.group)
        except KeyError:
            raise ConfigError(
                f"pipes.group: expected an existing group, found {cfg.pipes.group!r}"
            ) from None
    srcs = default_sources(sim=sim) | (sources or {})
    if "actuator" in only:
        lines.append(_check_actuator(cfg, backend or ("sim" if sim else "myrio"), config_path))
    if "central" in only:
        lines.append(_check_central(cfg, central_args))
    trackers = [s for s in SENSORS if f"tracker.{s}" in only]
    if trackers:
        _check_detector(cfg)
    missing = []  # every tracker's problem in one message: what to install, all at once
    for s in trackers:
        try:
            lines.append(_check_tracker(cfg, s, srcs[s]))
        except ConfigError as exc:
            missing.append(f"tracker.{s}: {exc}")
    if missing:
        hint = "" if sim else "; or run the simulated testbed: `fusion-svc up --sim`"
        raise ConfigError(" | ".join(missing) + hint)
    return Checked(cfg, tuple(lines))


def add_set_arguments(p: argparse.ArgumentParser) -> None:
    """``--source`` and ``--backend``: how the set is made up (``up`` and ``check-config``
    take the same, so that ``up`` checks exactly what it will start)."""
    p.add_argument(
        "--source",
        action="append",
        default=[],
        metavar="SENSOR=SPEC",
        help="capture source of one tracker, e.g. xbox360=freenect (repeatable)",
    )
    p.add_argument(
        "--backend",
        choices=("sim", "myrio"),
        default=None,
        help="actuator backend (default: sim with --sim, else myrio)",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p, fifo=False)
    p.add_argument(
        "--sim",
        action="store_true",
        help="check for the simulated testbed (as `up --sim`): sim cameras and sim plant",
    )
    add_set_arguments(p)
    p.add_argument(
        "--central-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="an argument central will get (repeatable), e.g. --central-arg=--ref-mm=700",
    )
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="NAME",
        help=f"check only this process (repeatable; one of {', '.join(PROCESSES)}): "
        "a systemd unit's ExecStartPre",
    )


def run(args: argparse.Namespace) -> int:
    checked = check(
        args.config,
        sim=args.sim,
        sources=parse_sources(args.source),
        backend=args.backend,
        central_args=tuple(args.central_arg),
        only=tuple(args.only) or PROCESSES,
    )
    for line in checked.lines:
        print(f"ok  {line}")
    return 0
