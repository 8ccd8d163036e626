"""FIFO endpoints with the semantics of DESIGN.md, and the taps beside them.

- Reader: ``O_RDWR | O_NONBLOCK`` (as systemd ``ListenFIFO=``), so it never sees EOF when a
  writer dies; :meth:`FifoReader.read` drains everything available and returns the frames in
  order (callers keep the newest). A ``seq`` gap from one writer is logged once, with the hint
  that another reader (``cat``) may be stealing frames.
- Writer: ``O_WRONLY | O_NONBLOCK``; ``ENXIO`` (no reader) and ``EPIPE`` (reader gone) mean
  "retry on the next frame"; ``EAGAIN`` (pipe full) drops the frame and counts it. Never blocks.
  ``seq`` advances only for frames that reached the pipe, so a gap seen by the reader means
  someone else read them.
- Pipe capacity is shrunk with ``F_SETPIPE_SZ`` so only a few frames can queue.
- Taps: each writer also writes each frame as one JSON line to ``tap/<pipe>`` whenever a reader
  holds that FIFO open, without blocking and without touching the real pipe.
- Safety: pipes are created ``0600`` (``0660`` with a group); a path that is a symlink, not a
  FIFO, owned by another user, or writable by others is refused with :class:`PipeError`.

This module and :mod:`fusion_svc.status` are the only ones that call ``os.open`` on the pipe
directory.
"""

from __future__ import annotations

import errno
import fcntl
import grp
import json
import logging
import os
import stat
import time
from pathlib import Path
from typing import Any

from . import wire
from .errors import PipeError

__all__ = [
    "PIPE_CAPACITY",
    "pipe_path",
    "tap_path",
    "ensure_dir",
    "ensure_fifo",
    "check_path",
    "FifoReader",
    "FifoWriter",
    "TapWriter",
    "TapReader",
]

log = logging.getLogger(__name__)

#: bytes a pipe may hold: one page, the kernel's minimum (≈ 15 track frames)
PIPE_CAPACITY = 4096
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)
TAP_DIR = "tap"
#: bad frames on a pipe are logged at most this often
_BAD_LOG_EVERY_S = 5.0


def pipe_path(fifo_dir: str | os.PathLike, name: str) -> Path:
    """Path of pipe ``name`` (``track.xbox360``, ``command``) in ``fifo_dir``."""
    return Path(fifo_dir) / name


def tap_path(fifo_dir: str | os.PathLike, name: str) -> Path:
    """Path of the tap of pipe ``name``."""
    return Path(fifo_dir) / TAP_DIR / name


def _gid(group: str | None) -> int | None:
    if group is None:
        return None
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        raise PipeError(f"pipe group: no such group {group!r}") from None


def check_path(path: str | os.PathLike, *, kind: str, group: str | None = None) -> os.stat_result:
    """Refuse an unsafe pipe (``kind='fifo'``) or pipe directory (``kind='dir'``): a symlink,
    the wrong type, another owner, writable by others; a directory writable by its group
    unless that group is ``group`` (``pipes.group``: its members share the set's pipes).

    Raises :class:`PipeError` saying which rule the path breaks.
    """
    p = Path(path)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        raise PipeError(f"{p}: does not exist") from None
    if stat.S_ISLNK(st.st_mode):
        raise PipeError(f"{p}: is a symlink; refusing it (expected a real {kind})")
    want = stat.S_ISFIFO if kind == "fifo" else stat.S_ISDIR
    if not want(st.st_mode):
        raise PipeError(
            f"{p}: expected a {'FIFO' if kind == 'fifo' else 'directory'}, "
            f"found {_describe(st.st_mode)}"
        )
    if st.st_uid != os.geteuid():
        raise PipeError(
            f"{p}: owned by uid {st.st_uid}, expected uid {os.geteuid()} (this process's user)"
        )
    if st.st_mode & stat.S_IWOTH:
        raise PipeError(
            f"{p}: writable by others (mode {stat.S_IMODE(st.st_mode):04o}); expected no 'o+w'"
        )
    if kind == "dir" and st.st_mode & stat.S_IWGRP and st.st_gid != _gid(group):
        why = "pipes.group is not set" if group is None else f"its group is not {group!r}"
        raise PipeError(
            f"{p}: writable by its group gid {st.st_gid} (mode {stat.S_IMODE(st.st_mode):04o}) "
            f"and {why}; expected no 'g+w', or pipes.group naming that group"
        )
    return st


def _open_fifo(path: Path, flags: int) -> int:
    """``os.open`` of a pipe that cannot be swapped under us: ``O_NOFOLLOW`` (a symlink put
    in its place is refused), then ``fstat`` of the descriptor actually opened (a FIFO, ours,
    not writable by others), on every open and re-open. Raises :class:`PipeError` naming the
    rule, OSError as ``os.open`` does."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise PipeError(f"{path}: is a symlink; refusing it (expected a real FIFO)") from None
        raise
    st = os.fstat(fd)
    problem = ""
    if not stat.S_ISFIFO(st.st_mode):
        problem = f"expected a FIFO, found {_describe(st.st_mode)} (swapped after its check?)"
    elif st.st_uid != os.geteuid():
        problem = f"owned by uid {st.st_uid}, expected uid {os.geteuid()} (this process's user)"
    elif st.st_mode & stat.S_IWOTH:
        problem = f"writable by others (mode {stat.S_IMODE(st.st_mode):04o}); expected no 'o+w'"
    if problem:
        os.close(fd)
        raise PipeError(f"{path}: {problem}")
    return fd


def _describe(mode: int) -> str:
    for test, name in (
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    ):
        if test(mode):
            return name
    return f"mode {mode:o}"


def ensure_dir(path: str | os.PathLike, *, group: str | None = None) -> Path:
    """Create the pipe directory (``0700``, ``0750`` with a group) if missing, then check it."""
    p = Path(path)
    if not os.path.lexists(p):
        p.mkdir(mode=0o750 if group else 0o700, parents=True, exist_ok=True)
        gid = _gid(group)
        if gid is not None:
            os.chown(p, -1, gid)
    check_path(p, kind="dir", group=group)
    return p


def ensure_fifo(path: str | os.PathLike, *, group: str | None = None) -> Path:
    """Create FIFO ``path`` (``0600``, ``0660`` with a group) if missing, then check it."""
    p = Path(path)
    if not os.path.lexists(p.parent):
        ensure_dir(p.parent, group=group)
    if not os.path.lexists(p):
        try:
            os.mkfifo(p, 0o660 if group else 0o600)
        except FileExistsError:
            pass  # another process made it first; checked below
        else:
            os.chmod(p, 0o660 if group else 0o600)  # mkfifo's mode is masked by umask
            gid = _gid(group)
            if gid is not None:
                os.chown(p, -1, gid)
    check_path(p, kind="fifo")
    return p


def _drain(fd: int) -> bytes:
    """Everything a non-blocking FIFO holds now (b"" when empty; never waits)."""
    chunks = []
    while True:
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            break
        except InterruptedError:
            continue
        if not chunk:  # no writer left (O_RDONLY only; O_RDWR never sees it): don't spin
            break
        chunks.append(chunk)
    return b"".join(chunks)


def _shrink(fd: int) -> None:
    try:
        fcntl.fcntl(fd, _F_SETPIPE_SZ, PIPE_CAPACITY)
    except OSError as exc:  # not fatal: the reader still keeps only the newest frame
        log.debug("F_SETPIPE_SZ failed on fd %d: %s", fd, exc)


class FifoReader:
    """The reading end of one pipe.

    Parameters
    ----------
    path : path of the FIFO (created if missing, checked either way)

    Attributes
    ----------
    decoder : the :class:`~fusion_svc.wire.FrameDecoder` (its counters: rejected, garbage)
    seq_gaps : frames missing from ``seq`` sequences (someone else read them)
    """

    def __init__(self, path: str | os.PathLike, *, group: str | None = None) -> None:
        self.path = ensure_fifo(path, group=group)
        self.name = self.path.name
        self._fd = _open_fifo(self.path, os.O_RDWR | os.O_NONBLOCK)
        _shrink(self._fd)
        self.decoder = wire.FrameDecoder()
        self.seq_gaps = 0
        self._gap_logged = False
        self._last_bad = 0
        self._last_bad_log = -1e9
        self._last_seq: dict[str, int] = {}

    def fileno(self) -> int:
        return self._fd

    def read(self) -> list[wire.Frame]:
        """Drain the pipe; return every complete frame now available, oldest first."""
        data = _drain(self._fd)
        frames: list[wire.Frame] = []
        # in pieces that the decoder's bounded buffer holds (it keeps at most max_frame bytes
        # between them): a pipe whose shrink failed can hold more than max_buffer bytes
        step = self.decoder.max_buffer - self.decoder.max_frame
        for i in range(0, max(len(data), 1), step):
            self.decoder.feed(data[i : i + step])
            frames.extend(self.decoder.iter_frames())
        for f in frames:
            self._check_seq(f)
        bad = self.decoder.rejected + self.decoder.garbage_bytes
        if bad > self._last_bad:
            now = time.monotonic()
            if now - self._last_bad_log >= _BAD_LOG_EVERY_S:  # rate-limited: a broken writer
                self._last_bad_log = now  # must not flood the journal
                log.warning(
                    "%s: %d bad frame(s) and %d garbage byte(s) so far; latest: %s",
                    self.name,
                    self.decoder.rejected,
                    self.decoder.garbage_bytes,
                    self.decoder.last_error,
                )
                self._last_bad = bad
        return frames

    def _check_seq(self, frame: wire.Frame) -> None:
        src, seq = frame.src, frame.seq
        last = self._last_seq.get(src)
        self._last_seq[src] = seq
        if last is None or seq <= last:  # first frame, or the writer restarted
            return
        if seq > last + 1:
            self.seq_gaps += seq - last - 1
            if not self._gap_logged:
                self._gap_logged = True
                log.warning(
                    "%s: frames %d..%d from %s never arrived. Is another process "
                    "reading this pipe (e.g. `cat %s`)? Use `cat %s` instead: taps "
                    "never take frames.",
                    self.name,
                    last + 1,
                    seq - 1,
                    src,
                    self.path,
                    self.path.parent / TAP_DIR / self.name,
                )

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> FifoReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TapWriter:
    """Writes JSON lines to a tap FIFO when, and only when, someone is reading it."""

    def __init__(self, path: str | os.PathLike, *, group: str | None = None) -> None:
        self.path = ensure_fifo(path, group=group)
        self._fd = -1
        self.dropped = 0
        self.lines = 0
        self.refused = 0  # opens refused: the tap is not a safe FIFO, or cannot be opened
        self._refused_logged = -1e9

    def _refused(self, exc: Exception) -> None:
        """A tap that cannot be opened safely is skipped (the real pipe carries on), counted,
        and logged at most every 10 s: a debugging view must never stop a control loop."""
        self.refused += 1
        now = time.monotonic()
        if now - self._refused_logged >= 10.0:
            self._refused_logged = now
            log.warning("tap %s: not written (%s); %d refusal(s)", self.path, exc, self.refused)

    def write(self, obj: dict[str, Any]) -> None:
        """Write one JSON line; silently skip when no reader; drop when the tap is full."""
        if self._fd < 0:
            try:
                self._fd = _open_fifo(self.path, os.O_WRONLY | os.O_NONBLOCK)
            except OSError as exc:
                if exc.errno in (errno.ENXIO, errno.ENOENT):
                    return
                self._refused(exc)
                return
            except PipeError as exc:  # a tap swapped for a file or a link: never write into it
                self._refused(exc)
                return
        line = (json.dumps(obj, separators=(",", ":")) + "\n").encode()
        try:
            os.write(self._fd, line)
            self.lines += 1
        except BlockingIOError:
            self.dropped += 1
        except BrokenPipeError:
            self.close()

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class FifoWriter:
    """The writing end of one pipe, with its tap.

    Use ``seq=writer.next_seq`` when building each frame: ``next_seq`` advances only when a
    frame reached the pipe.

    Attributes
    ----------
    sent, dropped (pipe full), unconnected (no reader yet / reader gone) : counters
    """

    def __init__(
        self, path: str | os.PathLike, *, tap: bool = True, group: str | None = None
    ) -> None:
        self.path = ensure_fifo(path, group=group)
        self.name = self.path.name
        self.tap = TapWriter(self.path.parent / TAP_DIR / self.name, group=group) if tap else None
        self._fd = -1
        self.next_seq = 0
        self.sent = 0
        self.dropped = 0
        self.unconnected = 0

    @property
    def connected(self) -> bool:
        return self._fd >= 0

    def send(self, frame: wire.Frame) -> bool:
        """Write one frame without blocking. Returns True if it reached the pipe."""
        data = wire.encode(frame)
        if self.tap is not None:
            self.tap.write(wire.to_json_dict(frame))
        if self._fd < 0 and not self._open():
            self.unconnected += 1
            return False
        try:
            n = os.write(self._fd, data)
        except BlockingIOError:
            self.dropped += 1
            return False
        except BrokenPipeError:
            self._close_fd()
            self.unconnected += 1
            return False
        if n != len(data):  # cannot happen for <= PIPE_BUF bytes; never pretend it went
            raise OSError(errno.EIO, f"{self.path}: short write {n}/{len(data)}")
        self.sent += 1
        self.next_seq += 1
        return True

    def _open(self) -> bool:
        try:
            self._fd = _open_fifo(self.path, os.O_WRONLY | os.O_NONBLOCK)
        except OSError as exc:
            if exc.errno in (errno.ENXIO, errno.ENOENT):
                return False
            raise
        _shrink(self._fd)
        return True

    def _close_fd(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def close(self) -> None:
        self._close_fd()
        if self.tap is not None:
            self.tap.close()

    def __enter__(self) -> FifoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TapReader:
    """Reads JSON lines from a tap FIFO (the recorder's and ``fusion-svc tap``'s view).

    Opened ``O_RDWR | O_NONBLOCK`` like the real readers, so a writer that restarts does not end
    the stream. A line longer than ``max_line`` bytes, or one that is not a JSON object, is
    dropped and counted in ``bad_lines``.
    """

    def __init__(
        self, path: str | os.PathLike, *, max_line: int = 65536, group: str | None = None
    ) -> None:
        self.path = ensure_fifo(path, group=group)
        self.name = self.path.name
        self._fd = _open_fifo(self.path, os.O_RDWR | os.O_NONBLOCK)
        self._buf = b""
        self.max_line = max_line
        self.bad_lines = 0

    def fileno(self) -> int:
        return self._fd

    def read(self) -> list[dict[str, Any]]:
        """Every complete line now available, parsed, oldest first."""
        self._buf += _drain(self._fd)
        *lines, self._buf = self._buf.split(b"\n")
        if len(self._buf) > self.max_line:
            self._buf = b""
            self.bad_lines += 1
        out = []
        for line in lines:
            try:
                obj = json.loads(line)
            except ValueError:
                self.bad_lines += 1
                continue
            if isinstance(obj, dict):
                out.append(obj)
            else:
                self.bad_lines += 1
        return out

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
