"""Central's persisted state: what a restarted central resumes from.

Central writes, a few times a second and atomically (a temporary file, then ``os.replace``),
``<fifo-dir>/central.state.json``: the set-point in force, the reference it was tracking, the
last command it sent and the monotonic time (one clock on one host, so a restarted process
can judge the file's age). A central that starts and finds the file fresh (written less than
``max_age_s`` ago) resumes from it: the set-point stays the saved one (no reference script
replayed from its start, no reference latched to wherever the head has sunk meanwhile), and
the controller starts from the current the valves apply now, so the command does not jump.
A stale, missing, unsafe or unreadable file is not resumed from: central starts afresh and
says why. The file is checked like the pipes (a regular file, not a symlink, owned by this
user, not writable by others) and created ``0600``.
"""

from __future__ import annotations

import json
import math
import os
import stat
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["SavedState", "state_path", "save_state", "load_state"]

#: the file's name in the pipe directory
NAME = "central.state.json"


@dataclass(frozen=True, slots=True)
class SavedState:
    """t_mono : float, s, monotonic time of the write;  setpoint_mm : the set-point in force;
    track_mm : float or None, the reference the controller tracked;  u_mA : the last command
    sent, mA;  controller : its name."""

    t_mono: float
    setpoint_mm: float
    track_mm: float | None
    u_mA: float
    controller: str


def state_path(fifo_dir: str | os.PathLike) -> Path:
    """Where central keeps its state in ``fifo_dir``."""
    return Path(fifo_dir) / NAME


def save_state(path: Path, state: SavedState) -> None:
    """Write ``state`` atomically (``0600``). Raises OSError; the caller counts and logs."""
    tmp = path.with_suffix(".json.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(asdict(state), f)
    os.replace(tmp, path)


def load_state(path: Path, *, now: float, max_age_s: float) -> tuple[SavedState | None, str]:
    """``(state, '')`` if ``path`` holds a safe, valid state written less than ``max_age_s``
    ago (monotonic ``now``), else ``(None, why not)``."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None, f"{path}: no saved state"
    except OSError as exc:
        return None, f"{path}: cannot read ({exc.strerror or exc})"
    if not stat.S_ISREG(st.st_mode):
        return None, f"{path}: not a regular file (a symlink or another kind): refused"
    if st.st_uid != os.geteuid():
        return None, f"{path}: owned by uid {st.st_uid}, not this user ({os.geteuid()}): refused"
    if st.st_mode & stat.S_IWOTH:
        return None, f"{path}: writable by others: refused"
    try:
        d = json.loads(path.read_text())
        s = SavedState(
            t_mono=float(d["t_mono"]),
            setpoint_mm=float(d["setpoint_mm"]),
            track_mm=None if d.get("track_mm") is None else float(d["track_mm"]),
            u_mA=float(d["u_mA"]),
            controller=str(d["controller"]),
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return None, f"{path}: not a valid state ({type(exc).__name__}: {exc})"
    numbers = (s.t_mono, s.setpoint_mm, s.u_mA) + (() if s.track_mm is None else (s.track_mm,))
    if not all(math.isfinite(v) for v in numbers):
        return None, f"{path}: not a valid state (a value is not finite)"
    age = now - s.t_mono
    if not 0.0 <= age <= max_age_s:
        return None, f"{path}: written {age:.1f} s ago, not within {max_age_s:g} s: stale"
    return s, ""
