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

from .errors import ConfigError
from .wire import FrameDecoder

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
    """All records of a recording, and the decoder (its counters say what was skipped)."""
    dec = FrameDecoder(max_frame=1 << 16, max_buffer=1 << 20)
    out: list[dict[str, Any]] = []
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise ConfigError(f"recording {path}: cannot open ({exc.strerror})") from None
    with f:
        for chunk in iter_chunks(f):
            dec.feed(chunk)
            out.extend(dec.iter_maps())
    return out, dec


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
