"""The e-stop flag: a file ``<fifo-dir>/estop`` that holds the valves until a person clears it.

Contract (``fusion-svc estop``, :mod:`fusion_svc.estop_cmd`, writes and clears it; a hardware
button's script may write it too)::

    <fifo-dir>/estop   JSON {"mode": "hold" | "vent", "by": "user@host/pid", "t_wall": s}

- **Present = e-stop.** Whatever the file holds: a flag that cannot be read or parsed, a
  symlink, another user's file, still stops (the safe reading); its content only chooses
  ``vent`` over ``hold``, and an unreadable one means the configured default.
- Written through a new temporary (``O_EXCL | O_NOFOLLOW``) renamed over the flag
  (:func:`fusion_svc.status.write_atomic`): a reader sees the whole flag or none.
- **Only** :func:`clear_flag` (``fusion-svc estop --clear``, a person) removes it: central and
  the actuator read it and never remove it.

:func:`flag_present` is one ``lstat`` (the actuator calls it on every loop iteration);
:func:`read_flag` reads at most :data:`MAX_FLAG_BYTES`.
"""

from __future__ import annotations

import getpass
import json
import os
import socket
import stat
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import ConfigError
from .status import write_atomic

__all__ = [
    "FLAG_NAME",
    "ESTOP_MODES",
    "MAX_FLAG_BYTES",
    "EstopFlag",
    "flag_path",
    "flag_present",
    "parse_flag",
    "read_flag",
    "write_flag",
    "clear_flag",
    "who",
]

FLAG_NAME = "estop"
#: what an e-stop does to the valves: ``hold`` closes both, ``vent`` opens the outlet
ESTOP_MODES = ("hold", "vent")
MAX_FLAG_BYTES = 4096


@dataclass(frozen=True, slots=True)
class EstopFlag:
    """An e-stop in force.

    mode : ``hold`` | ``vent``;  by : who set it (``user@host/pid``, or why it is unknown)
    t_wall : float or None, s since the epoch, when it was set (None: unknown)
    problem : '' for a well-formed flag; else why its content was not used (the e-stop holds)
    """

    mode: str
    by: str
    t_wall: float | None
    problem: str = ""


def flag_path(fifo_dir: str | os.PathLike) -> Path:
    """Path of the e-stop flag in a pipe directory."""
    return Path(fifo_dir) / FLAG_NAME


def flag_present(fifo_dir: str | os.PathLike) -> bool:
    """Whether the flag exists (anything at its path, a dangling symlink too): one ``lstat``."""
    try:
        os.lstat(flag_path(fifo_dir))
    except FileNotFoundError:
        return False
    except OSError:  # cannot even look (permissions): the safe answer
        return True
    return True


def parse_flag(text: str, *, default_mode: str) -> EstopFlag:
    """The flag's content (pure). A bad content is still an e-stop, in ``default_mode``."""
    try:
        doc = json.loads(text)
    except ValueError as exc:
        return EstopFlag(default_mode, "?", None, f"not JSON ({exc})")
    if not isinstance(doc, dict):
        return EstopFlag(default_mode, "?", None, f"expected a JSON object, found {doc!r:.60}")
    by = doc.get("by")
    by = by[:120] if isinstance(by, str) else "?"
    t = doc.get("t_wall")
    t_wall = float(t) if isinstance(t, (int, float)) and not isinstance(t, bool) else None
    mode = doc.get("mode")
    if mode not in ESTOP_MODES:
        return EstopFlag(
            default_mode, by, t_wall, f"mode expected 'hold' or 'vent', found {mode!r}"
        )
    return EstopFlag(mode, by, t_wall)


def read_flag(fifo_dir: str | os.PathLike, *, default_mode: str = "hold") -> EstopFlag | None:
    """The e-stop in force, or None when there is no flag. Never raises: a flag that cannot be
    read safely (a symlink, not a regular file, another user's, unreadable) is an e-stop in
    ``default_mode`` with the problem named."""
    path = flag_path(fifo_dir)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    except OSError as exc:
        return EstopFlag(default_mode, "?", None, f"{path}: cannot open ({exc.strerror or exc})")
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return EstopFlag(default_mode, "?", None, f"{path}: not a regular file")
        if st.st_uid != os.geteuid():
            return EstopFlag(default_mode, "?", None, f"{path}: owned by uid {st.st_uid}")
        data = os.read(fd, MAX_FLAG_BYTES + 1)
    except OSError as exc:
        return EstopFlag(default_mode, "?", None, f"{path}: cannot read ({exc.strerror or exc})")
    finally:
        os.close(fd)
    if len(data) > MAX_FLAG_BYTES:
        return EstopFlag(default_mode, "?", None, f"{path}: larger than {MAX_FLAG_BYTES} bytes")
    return parse_flag(data.decode("utf-8", "replace"), default_mode=default_mode)


def who() -> str:
    """``user@host/pid`` of this process."""
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = f"uid{os.geteuid()}"
    return f"{user}@{socket.gethostname()}/{os.getpid()}"


def write_flag(fifo_dir: str | os.PathLike, mode: str, *, by: str | None = None) -> EstopFlag:
    """Set the e-stop (atomically; an existing flag is replaced). Raises ConfigError for a bad
    ``mode``, OSError when the file cannot be written."""
    if mode not in ESTOP_MODES:
        raise ConfigError(f"estop mode: expected 'hold' or 'vent', found {mode!r}")
    flag = EstopFlag(mode, by or who(), time.time())
    doc = {"mode": flag.mode, "by": flag.by, "t_wall": flag.t_wall}
    write_atomic(flag_path(fifo_dir), json.dumps(doc), mode=0o600)
    return flag


def clear_flag(fifo_dir: str | os.PathLike) -> bool:
    """Remove the flag (a person's act: ``fusion-svc estop --clear``); whether there was one."""
    try:
        os.unlink(flag_path(fifo_dir))
    except FileNotFoundError:
        return False
    return True
