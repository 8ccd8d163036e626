"""The recording file: reading back what :class:`fusion_svc.record.Recorder` wrote.

A recording (``run.msgpack``) is a stream of msgpack maps, one per record::

    {"pipe": "track.xbox360" | "track.kinect_v2" | "command" | ... | "world" | "status",
     "t_rx": monotonic s when the recorder saw it, "frame": {the frame's map}}

Reading needs only the frame decoder, so the offline readers (``calibrate``, the report, the
benches) import this module and not the recorder, which also samples the simulated testbed's
world state.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, BinaryIO, Iterator

import msgpack

from .errors import ConfigError
from .wire import FrameDecoder

#: the first byte of a msgpack map (fixmap, map16, map32)
_MAP_START = frozenset(range(0x80, 0x90)) | {0xDE, 0xDF}

log = logging.getLogger(__name__)

__all__ = ["iter_chunks", "read_recording", "cut_incomplete_tail"]


def iter_chunks(src: BinaryIO) -> Iterator[bytes]:
    """The bytes of ``src`` in chunks of up to 64 KiB, until end of file."""
    while True:
        chunk = src.read1(65536) if hasattr(src, "read1") else src.read(65536)
        if not chunk:
            return
        yield chunk


def read_recording(path: str | Path) -> tuple[list[dict[str, Any]], FrameDecoder]:
    """All records of a recording, and the decoder (its counters say what was skipped; its
    ``pending`` is the length of an incomplete last record, a write stopped half-way).

    A live pipe's decoder waits for the rest of a half-received map; a file has no rest. At
    its end, bytes that cannot complete are either that last record's start, or garbage that
    looked like a map's start and swallowed whole records behind it: those are found again
    (:func:`_resync`) and the garbage counted, so no whole record is lost behind it.
    """
    dec = _decoder()
    out: list[dict[str, Any]] = []
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise ConfigError(f"recording {path}: cannot open ({exc.strerror})") from None
    with f:
        for chunk in iter_chunks(f):
            dec.feed(chunk)
            out.extend(dec.iter_maps())
    while dec.pending:
        skip = _resync(dec.pending_bytes())
        if skip is None:  # nothing whole behind the head: the incomplete last record
            break
        rest = dec.pending_bytes()[skip:]
        nxt = _decoder()
        nxt.frames, nxt.rejected = dec.frames, dec.rejected
        nxt.garbage_bytes, nxt.last_error = dec.garbage_bytes + skip, dec.last_error
        nxt.feed(rest)
        out.extend(nxt.iter_maps())
        dec = nxt
    return out, dec


def _decoder() -> FrameDecoder:
    return FrameDecoder(max_frame=1 << 16, max_buffer=1 << 20)


def _resync(tail: bytes) -> int | None:
    """The offset (> 0) in ``tail`` of the first whole record (a map with ``pipe``, ``t_rx``
    and ``frame``) that starts after its first byte, or None when there is none."""
    for i in range(1, len(tail)):
        if tail[i] not in _MAP_START:
            continue
        unp = msgpack.Unpacker(raw=False, max_buffer_size=1 << 20, max_array_len=64, max_map_len=64)
        unp.feed(tail[i : i + (1 << 16) + 1])
        try:
            obj = unp.unpack()
        except Exception:  # noqa: BLE001 - any failure: not a record here
            continue
        if (
            isinstance(obj, dict)
            and isinstance(obj.get("pipe"), str)
            and isinstance(obj.get("t_rx"), (int, float))
            and isinstance(obj.get("frame"), dict)
        ):
            return i
    return None


def cut_incomplete_tail(path: Path) -> int:
    """Cut an incomplete last record (a write stopped half-way) off an existing recording, so
    that records appended after it stay readable; returns the bytes cut."""
    if not path.exists() or path.stat().st_size == 0:
        return 0
    _, dec = read_recording(path)
    if dec.pending:
        size = path.stat().st_size
        os.truncate(path, size - dec.pending)
        log.warning(
            "recording %s: cut off %d byte(s) of an incomplete last record before appending",
            path,
            dec.pending,
        )
    return dec.pending
