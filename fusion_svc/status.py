"""Status files (one per process, rewritten at 1 Hz) and the process table built from them.

Each process writes ``<fifo_dir>/status/<name>.json`` atomically (write + rename) at most once
a second: its pid, state, start time and counters. :func:`collect` joins those files with
psutil's view of each pid (CPU %, RSS, uptime) and with the supervisor's restart counts.

The status directory is checked like the pipe directory (:mod:`fusion_svc.pipes`), whether
:class:`StatusWriter` made it or found it: a real directory (not a symlink), owned by this
process's user, not writable by others, and not writable by its group unless that group is the
configured ``pipes.group``. A bad one at start-up is a :class:`~fusion_svc.errors.PipeError`
(the process exits 78 with the reason); one that goes bad later (replaced, made writable) is a
write failure, counted and never raised. Files are written through a descriptor of the
directory that was checked, so a directory swapped for a symlink is never written through.
"""

from __future__ import annotations

import contextlib
import errno
import grp
import json
import logging
import math
import os
import stat
import time
from pathlib import Path
from typing import Any

import psutil

from .config import SENSORS
from .errors import PipeError
from .pipes import ensure_dir
from .sdnotify import Notifier

__all__ = [
    "PROCESS_NAMES",
    "StatusWriter",
    "read_status",
    "collect",
    "loop_summary",
    "status_dir",
    "check_status_dir",
    "write_atomic",
]

log = logging.getLogger(__name__)

#: the processes of the set, as they appear in status output
PROCESS_NAMES = ("tracker.xbox360", "tracker.kinect_v2", "central", "actuator")


def status_dir(fifo_dir: str | os.PathLike) -> Path:
    """Directory of the status files in a pipe directory."""
    return Path(fifo_dir) / "status"


def _group_gid(group: str | None) -> int | None:
    if not group:
        return None
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        raise PipeError(f"pipes.group: no such group {group!r}") from None


def _dir_problem(st: os.stat_result, gid: int | None) -> str:
    """What is wrong with a status directory whose (l)stat is ``st`` ('' if nothing); ``gid``:
    the configured ``pipes.group``'s gid, the only group that may have write access."""
    mode = stat.S_IMODE(st.st_mode)
    if stat.S_ISLNK(st.st_mode):
        return "is a symlink; refusing it (expected a real directory)"
    if not stat.S_ISDIR(st.st_mode):
        return f"expected a directory, found mode {stat.filemode(st.st_mode)}"
    if st.st_uid != os.geteuid():
        return f"owned by uid {st.st_uid}, expected uid {os.geteuid()} (this process's user)"
    if st.st_mode & stat.S_IWOTH:
        return f"writable by others (mode {mode:04o}); expected no 'o+w'"
    if st.st_mode & stat.S_IWGRP and st.st_gid != gid:
        allowed = "pipes.group is not set" if gid is None else f"pipes.group is gid {gid}"
        return (
            f"writable by its group gid {st.st_gid} (mode {mode:04o}); expected no 'g+w' "
            f"({allowed})"
        )
    return ""


def check_status_dir(path: str | os.PathLike, *, group: str | None = None) -> int:
    """Open the status directory ``path`` and check the directory actually opened (see the
    module's rules); returns its descriptor (``O_DIRECTORY | O_NOFOLLOW``; the caller closes
    it). ``group``: the configured ``pipes.group`` ('' or None: none). Raises
    :class:`~fusion_svc.errors.PipeError` naming the path and the rule it breaks."""
    p = os.fspath(path)
    gid = _group_gid(group)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        problem = ""
        if exc.errno in (errno.ELOOP, errno.ENOTDIR):  # a symlink or not a directory
            with contextlib.suppress(OSError):
                problem = _dir_problem(os.lstat(p), gid)
        problem = problem or f"cannot open ({exc.strerror})"
        raise PipeError(f"status directory {p}: {problem}") from None
    problem = _dir_problem(os.fstat(fd), gid)
    if problem:
        os.close(fd)
        raise PipeError(f"status directory {p}: {problem}")
    return fd


def _make_status_dir(path: Path, group: str | None) -> None:
    """Create the status directory (``0700``, ``0750`` with a group) if nothing is there."""
    if os.path.lexists(path):
        return
    if not os.path.lexists(path.parent):  # the pipe directory, made and checked as pipes do
        ensure_dir(path.parent, group=group or None)
    try:
        path.mkdir(mode=0o750 if group else 0o700)
    except FileExistsError:
        return  # another process made it first; checked by the caller
    gid = _group_gid(group)
    if gid is not None:
        os.chown(path, -1, gid)


class StatusWriter:
    """Writes one process's status file, at most every ``period_s`` (1 Hz by default).

    A loop builds the fields only when the file is due, not on every wake-up::

        if status.due(now):
            status.update(now, **fields())

    ``group``: the configured ``pipes.group`` (None: none), the one group allowed write access
    to the status directory. Raises :class:`~fusion_svc.errors.PipeError` if the directory is
    unsafe (:func:`check_status_dir`).
    """

    def __init__(
        self,
        fifo_dir: str | os.PathLike,
        name: str,
        *,
        period_s: float = 1.0,
        group: str | None = None,
    ) -> None:
        self.dir = status_dir(fifo_dir)
        self.group = group or None
        _make_status_dir(self.dir, self.group)
        self._dir_fd = check_status_dir(self.dir, group=self.group)
        st = os.fstat(self._dir_fd)
        self._dir_id = (st.st_dev, st.st_ino)
        self.path = self.dir / f"{name}.json"
        self.name = name
        self.period_s = period_s
        self.started_wall = time.time()
        self._last = -1e9
        self._last_error_log = -1e9
        self.errors = 0
        self.notifier = Notifier()  # systemd's watchdog rides on this heartbeat

    @property
    def next_due(self) -> float:
        """Monotonic time of the next periodic write (for loops computing a select timeout)."""
        return self._last + self.period_s

    def due(self, now: float) -> bool:
        """Whether :meth:`update` at ``now`` (monotonic s) writes the file without ``force``:
        a period has passed since the last write. Cheap: call it on every wake-up."""
        return now - self._last >= self.period_s

    def update(self, now: float, *, force: bool = False, **fields: Any) -> bool:
        """Write the file if it is :meth:`due` (or ``force``).

        ``now`` is monotonic seconds. Returns whether it wrote; a write that fails (directory
        gone, disk full) is counted in ``errors`` and logged at most every 10 s, never raised.
        Under systemd each update is also the unit's watchdog heartbeat
        (:mod:`fusion_svc.sdnotify`: ``READY=1`` the first time, then ``WATCHDOG=1``;
        ``STOPPING=1`` for ``state="stopped"``).
        """
        if not force and not self.due(now):
            return False
        self._last = now
        if fields.get("state") == "stopped":
            self.notifier.stopping()
        else:  # the loop turned: alive, whether or not the file can be written
            self.notifier.heartbeat()
        doc = {
            "name": self.name,
            "pid": os.getpid(),
            "started_wall": self.started_wall,
            "t_mono": now,
            "wall": time.time(),
        } | fields
        try:
            write_atomic(
                self.path,
                json.dumps(doc, separators=(",", ":"), default=_jsonable),
                mode=0o644,
                dir_fd=self._checked_dir(),
            )
        except (OSError, PipeError) as exc:  # a heartbeat must never stop a control loop
            self.errors += 1
            if now - self._last_error_log >= 10.0:
                self._last_error_log = now
                log.warning(
                    "status file %s: cannot write (%s); %d failure(s) so far",
                    self.path,
                    getattr(exc, "strerror", None) or exc,
                    self.errors,
                )
            return False
        return True

    def _checked_dir(self) -> int:
        """The descriptor to write through: the checked directory while the path still names
        it and it still passes the rules; a directory put in its place is checked afresh
        (and used if it passes). Raises PipeError or OSError (counted by :meth:`update`)."""
        st = os.lstat(self.dir)
        problem = _dir_problem(st, _group_gid(self.group))
        if problem:
            raise PipeError(f"status directory {self.dir}: {problem}")
        if (st.st_dev, st.st_ino) != self._dir_id:  # replaced (by a checked-good directory?)
            fd = check_status_dir(self.dir, group=self.group)
            os.close(self._dir_fd)
            self._dir_fd = fd
            new = os.fstat(fd)
            self._dir_id = (new.st_dev, new.st_ino)
            log.warning("status directory %s was replaced; checked it again", self.dir)
        return self._dir_fd

    def close(self) -> None:
        """Close the status directory's descriptor (also done when the writer is collected)."""
        fd, self._dir_fd = getattr(self, "_dir_fd", -1), -1
        if fd >= 0:
            os.close(fd)

    def __del__(self) -> None:
        with contextlib.suppress(OSError):
            self.close()


def write_atomic(path: Path, text: str, *, mode: int = 0o600, dir_fd: int | None = None) -> None:
    """Write ``text`` to ``path`` atomically: a new temporary file beside it, created
    ``O_EXCL | O_NOFOLLOW`` (a symlink or a hard link planted there is never written
    through: a stale one is unlinked first), then renamed over ``path``. With ``dir_fd`` (a
    descriptor of ``path``'s directory) both names are taken relative to it, so the directory
    cannot be swapped between a check and the write. Raises OSError."""
    tmp = path.with_name(path.name + ".tmp")
    if dir_fd is not None:
        tmp, path = Path(tmp.name), Path(path.name)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp, dir_fd=dir_fd)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    fd = os.open(tmp, flags, mode, dir_fd=dir_fd)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)


def _jsonable(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    return str(o)


#: the largest status file read, bytes (a bigger one is skipped)
MAX_STATUS_BYTES = 1 << 20
_read_warned: set[tuple[str, str]] = set()


def _read_refused(d: Path, why: str) -> dict[str, dict[str, Any]]:
    if (str(d), why) not in _read_warned:  # once per directory and reason
        _read_warned.add((str(d), why))
        log.warning("status directory %s: %s; not reading it", d, why)
    return {}


def read_status(fifo_dir: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Every status file in the directory, by process name; empty when there is none.

    What is read drives displays, `fusion-svc status` and the supervisor's hang detection, so
    it is read as carefully as it is written: a status directory that is a symlink, not a
    directory, or writable by others is not read at all (logged once, naming the rule); a
    file that is a symlink, not a regular file, not owned by the directory's owner, over
    :data:`MAX_STATUS_BYTES` or not JSON is skipped. Files are opened relative to the
    directory actually checked (``dir_fd``)."""
    out: dict[str, dict[str, Any]] = {}
    d = status_dir(fifo_dir)
    try:
        dfd = os.open(d, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return out
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENOTDIR):
            return _read_refused(d, "is a symlink or not a directory")
        return _read_refused(d, f"cannot open ({exc.strerror})")
    try:
        dst = os.fstat(dfd)
        if dst.st_mode & stat.S_IWOTH:
            mode = stat.S_IMODE(dst.st_mode)
            return _read_refused(d, f"writable by others (mode {mode:04o})")
        for name in sorted(os.listdir(dfd)):
            if name.startswith(".") or not name.endswith(".json"):
                continue
            doc = _read_one(dfd, name, dst.st_uid)
            if doc is not None:
                out[name[: -len(".json")]] = doc
    finally:
        os.close(dfd)
    return out


def _read_one(dfd: int, name: str, owner: int) -> dict[str, Any] | None:
    """One status file of the directory ``dfd`` (owned by ``owner``), or None (skipped)."""
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=dfd)
    except OSError:  # gone, a symlink (ELOOP), unreadable
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != owner or st.st_size > MAX_STATUS_BYTES:
            return None
        doc = json.loads(os.read(fd, MAX_STATUS_BYTES + 1))
    except (OSError, ValueError):
        return None
    finally:
        os.close(fd)
    return doc if isinstance(doc, dict) else None


#: a central status file older than this (wall s) no longer describes the loop now
STALE_S = 5.0
#: the states a status file says when its process stopped on purpose
_FINAL = ("stopped", "exited")


def _row_state(st: dict[str, Any], sup_child: dict[str, Any] | None) -> tuple[str, bool]:
    """``(state, running)`` of one process from its status file ``st`` and the supervisor's
    row for it (None: no supervisor): the file's own state while its pid runs (and is the same
    process: not a reused pid); ``stopped`` / ``exited`` when the process said so at its end,
    or that (or ``fatal``, ``backoff``) when the supervisor says so; else ``dead`` (it ended
    without a word: killed, crashed)."""
    try:
        p = psutil.Process(int(st["pid"]))
        # a pid reused by a later process: created after the status file's process was
        same = p.create_time() <= float(st.get("started_wall", math.inf)) + 1.0
        if same and p.status() != psutil.STATUS_ZOMBIE:
            return str(st.get("state", "unknown")), True
    except (psutil.Error, KeyError, TypeError, ValueError):
        pass
    if st.get("state") in _FINAL:
        return str(st["state"]), False
    if sup_child is not None and sup_child.get("state") in (*_FINAL, "fatal", "backoff"):
        return str(sup_child["state"]), False
    return "dead", False


def _round(v: Any, ndigits: int = 2) -> Any:
    """A number rounded for people (status output); anything else as it is."""
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    return round(float(v), ndigits) if ok else v


def loop_summary(files: dict[str, dict[str, Any]], *, now_wall: float) -> dict[str, Any] | None:
    """The control loop as central's (and the actuator's, the trackers') status files last
    described it, or None without a central status file.

    Keys:

    - ``age_s``: s since central wrote it; ``stale``: older than :data:`STALE_S`, or central
      stopped (the values are the last ones, not now's);
    - ``mode``: ``track`` | ``hold`` | ``starting`` | ``stopped`` …;
    - ``depth_mm``, ``sigma_mm``: the fused depth and its standard deviation √P₀₀, mm (None
      before the first estimate, or on hold);
    - ``ref_mm``: the set-point; ``track_mm``: the reference the controller tracks toward it;
    - ``command_mA``: central's command, signed (+ inflates); ``applied``: the actuator's
      state and the applied ``inlet_mA`` / ``outlet_mA``;
    - ``beam_hold``, ``reason``: the tick's own hold and its reason; ``permit``,
      ``beam_reason``, ``beam_detail``: the beam permit central sends (the interlock: also
      withheld for the actuator's health, the e-stop; None before the first); ``no_camera``:
      the supervisor says every tracker gave up;
    - ``cameras``: per sensor, its tracker's ``state`` and ``fps``, and whether central
      counts it ``healthy`` and ``fused`` it.
    """
    c = files.get("central")
    if c is None:
        return None
    fused = c.get("fused") or {}
    x, P = fused.get("x"), fused.get("P")
    depth = sigma = None
    if isinstance(x, list) and x and isinstance(P, list) and P and isinstance(P[0], list):
        depth = float(x[0])
        sigma = round(math.sqrt(max(0.0, float(P[0][0]))), 3)
    act = files.get("actuator")
    cameras = {}
    for s in SENSORS:
        t = files.get(f"tracker.{s}", {})
        cameras[s] = {
            "state": t.get("state"),
            "fps": t.get("fps"),
            "healthy": s in (c.get("healthy") or []),
            "fused": s in (fused.get("sensors") or []),
        }
    age = now_wall - float(c.get("wall", now_wall))
    return {
        "age_s": round(age, 1),
        "stale": age > STALE_S or c.get("state") == "stopped",
        "mode": c.get("state"),
        "depth_mm": None if depth is None else round(depth, 2),
        "sigma_mm": sigma,
        "ref_mm": _round(c.get("ref_mm")),
        "track_mm": _round(c.get("track_mm")),
        "command_mA": _round(c.get("u_mA")),
        "applied": None
        if act is None
        else {"state": act.get("state")}
        | {k: _round(act.get(k)) for k in ("inlet_mA", "outlet_mA")},
        "beam_hold": c.get("beam_hold"),
        "reason": c.get("reason", ""),
        "permit": c.get("permit") if isinstance(c.get("permit"), bool) else None,
        "beam_reason": c.get("beam_reason") or "",
        "beam_detail": c.get("beam_detail") or "",
        "no_camera": bool(files.get("supervisor", {}).get("no_camera", False)),
        "cameras": cameras,
    }


def collect(fifo_dir: str | os.PathLike, *, cpu_interval_s: float = 0.2) -> dict[str, Any]:
    """The process table and the loop: ``{"processes": {NAME: {pid, state, cpu_percent,
    rss_mb, uptime_s, restarts}}, "loop": loop_summary(...), "running": N, "seen": bool}``
    for the names in :data:`PROCESS_NAMES`. A process's state is its status file's while it
    runs, ``stopped`` (``exited``, ``fatal``) after an end it or the supervisor announced,
    ``dead`` after one it did not, ``absent`` without a status file. ``running`` counts the
    processes running; ``seen`` says whether any status file of the set is there at all."""
    files = read_status(fifo_dir)
    sup = files.get("supervisor", {})
    restarts = sup.get("restarts", {})
    children = sup.get("children", {}) if sup else {}
    procs: dict[str, Any] = {}
    handles: dict[str, psutil.Process] = {}
    for name in PROCESS_NAMES:
        st = files.get(name)
        row: dict[str, Any] = {
            "pid": None,
            "state": "absent",
            "cpu_percent": None,
            "rss_mb": None,
            "uptime_s": None,
            "restarts": int(restarts.get(name, 0)),
        }
        if st is not None:
            row["pid"] = st.get("pid")
            # where the process is not running, the supervisor's word on it counts (a tracker
            # it stopped writes no "stopped" of its own; one waiting to restart is "backoff")
            row["state"], alive = _row_state(st, children.get(name))
            if alive:
                try:
                    p = psutil.Process(int(st["pid"]))
                    p.cpu_percent(None)
                    handles[name] = p
                except (psutil.Error, KeyError, TypeError, ValueError):
                    row["state"] = "dead"
        procs[name] = row
    if handles:
        time.sleep(cpu_interval_s)
    for name, p in list(handles.items()):
        try:
            with p.oneshot():
                procs[name]["cpu_percent"] = round(p.cpu_percent(None), 1)
                procs[name]["rss_mb"] = round(p.memory_info().rss / 2**20, 1)
                procs[name]["uptime_s"] = round(time.time() - p.create_time(), 1)
        except psutil.Error:  # it ended while its CPU was measured: what did it say?
            st = read_status(fifo_dir).get(name, {})
            procs[name]["state"] = _row_state(st, children.get(name))[0] if st else "dead"
            del handles[name]
    return {
        "processes": procs,
        "loop": loop_summary(files, now_wall=time.time()),
        "running": len(handles),
        "seen": any(n in files for n in (*PROCESS_NAMES, "supervisor")),
    }
