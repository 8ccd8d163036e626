"""Operator actions → the CLI commands an operator would type, run as subprocesses.

The console has no control logic: each button runs ``python -m fusion_svc …`` with the
console's ``--fifo-dir`` (and ``--config``), and shows what the command printed and its exit
status. So a set-point is checked exactly as ``fusion-svc setpoint`` checks it (the form here,
then central's limits, whose verdict the command prints), and an e-stop is exactly
``fusion-svc estop``.

=========  ==========================================  =====================================
action     command                                     confirmation on the page
=========  ==========================================  =====================================
setpoint   ``setpoint MM`` or ``setpoint --by ±MM``    yes: the patient moves
hold       ``estop`` (valves closed, latched)           no
vent       ``estop --vent`` (bladder vented)            yes: the patient moves
estop      ``estop``                                    no
clear      ``estop --clear`` (control resumes)          yes: control may move the patient
=========  ==========================================  =====================================

``hold`` and ``estop`` run the same command today: the pipes offer no separate, unlatched
hold to an operator (central's ``hold`` mode is its own decision). The ``estop`` command is
issue 8's; where it is not installed the button shows the command's error.
"""

from __future__ import annotations

import asyncio
import math
import sys
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError
from ..setpoint_cmd import frame_from_args

__all__ = ["ACTIONS", "ActionResult", "argv_for", "run_action"]

#: action → (CLI arguments after ``python -m fusion_svc``, whether the page confirms first)
ACTIONS: dict[str, tuple[tuple[str, ...], bool]] = {
    "setpoint": (("setpoint",), True),
    "hold": (("estop",), False),
    "vent": (("estop", "--vent"), True),
    "estop": (("estop",), False),
    "clear": (("estop", "--clear"), True),
}
#: the most a command may take (``setpoint`` waits up to 1.5 s for central's verdict)
TIMEOUT_S = 10.0
_TAIL = 2000


@dataclass(frozen=True, slots=True)
class ActionResult:
    """What one action did. ``rc`` None: it did not finish within :data:`TIMEOUT_S`."""

    action: str
    argv: tuple[str, ...]
    rc: int | None
    stdout: str
    stderr: str

    @property
    def ok(self) -> bool:
        return self.rc == 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "action": self.action,
            "command": "fusion-svc " + " ".join(self.argv[3:]),
            "rc": self.rc,
            "ok": self.ok,
            "stdout": self.stdout,
            "stderr": self.stderr,
        }


def _number(body: dict[str, Any], key: str) -> float | None:
    v = body.get(key)
    if v is None or v == "":
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"setpoint: {key} expected a number of mm, found {v!r}") from None
    if not math.isfinite(f):
        raise ConfigError(f"setpoint: {key} expected a finite number of mm, found {v!r}")
    return f


def argv_for(
    action: str, body: dict[str, Any], *, fifo_dir: str, config: str | None
) -> tuple[str, ...]:
    """The command line for ``action`` with the request's ``body``.

    Parameters
    ----------
    action : one of :data:`ACTIONS`
    body : for ``setpoint``, ``{"mm": absolute mm}`` or ``{"by": relative mm}``; else ignored
    fifo_dir, config : passed on as ``--fifo-dir`` and ``--config``

    Raises :class:`ConfigError` naming the bad input (unknown action, both or neither of
    ``mm`` and ``by``, a value ``fusion-svc setpoint`` would refuse).
    """
    if action not in ACTIONS:
        raise ConfigError(f"action: expected one of {sorted(ACTIONS)}, found {action!r}")
    args = list(ACTIONS[action][0])
    if action == "setpoint":
        mm, by = _number(body, "mm"), _number(body, "by")
        frame_from_args(mm, by, t_send=0.0)  # the CLI's own checks, same messages
        args += [f"{mm:g}"] if by is None else ["--by", f"{by:+g}"]
    args += ["--fifo-dir", fifo_dir]
    if config:
        args += ["--config", config]
    return (sys.executable, "-m", "fusion_svc", *args)


async def run_action(action: str, argv: tuple[str, ...]) -> ActionResult:
    """Run the command; its output (tails) and exit status. Never raises for its failure."""
    try:
        proc = await asyncio.create_subprocess_exec(
            *argv,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
    except OSError as exc:
        return ActionResult(action, argv, -1, "", f"could not start the command: {exc}")
    try:
        out, err = await asyncio.wait_for(proc.communicate(), TIMEOUT_S)
    except TimeoutError:
        proc.kill()
        out, err = await proc.communicate()
        return ActionResult(
            action,
            argv,
            None,
            out.decode(errors="replace")[-_TAIL:],
            err.decode(errors="replace")[-_TAIL:] + f"\n(killed after {TIMEOUT_S:g} s)",
        )
    return ActionResult(
        action,
        argv,
        proc.returncode,
        out.decode(errors="replace")[-_TAIL:],
        err.decode(errors="replace")[-_TAIL:],
    )
