"""Frames on the pipes: the ``track``, ``command``, ``setpoint``, ``beam`` and ``actuator`` frames
of DESIGN.md, and their framing.

This module, with its parts listed below, is the only one that turns frames into bytes and
bytes into frames.

- :func:`encode` packs one frame into one msgpack map of at most :data:`MAX_FRAME` bytes, so
  that one ``write()`` of it on a FIFO is atomic.
- :func:`from_map` validates a decoded map and returns a frame, or raises :class:`FrameError`
  naming the key, the expected and the found value.
- :class:`FrameDecoder` is a streaming decoder in the style of msgpack's ``Unpacker``: it does
  no I/O, you :meth:`~FrameDecoder.feed` it bytes and iterate :meth:`~FrameDecoder.iter_frames`
  (validated frames) or :meth:`~FrameDecoder.iter_maps` (raw maps); half a frame is "not yet",
  not an error; garbage and bad frames are rejected, counted and skipped (it resynchronises on
  the next byte that can start a map); its buffer is bounded because the peer is untrusted.

The implementation is split by cohesion into sibling modules, all re-exported here (import
from this module, never from its parts):

- :mod:`fusion_svc.wire_frames`: the schema constants, the frame dataclasses and
  :func:`to_json_dict` (frame → map);
- :mod:`fusion_svc.wire_validate`: :func:`from_map` (untrusted map → frame) with its
  plausibility bounds and field checks;
- :mod:`fusion_svc.wire_decoder`: :class:`FrameDecoder` (bytes → maps → frames, bounded and
  resynchronising);
- this module: packing a frame or a record into bytes (:func:`encode`, :func:`pack_map`).
"""

from __future__ import annotations

from typing import Any

import msgpack

from .errors import FrameError
from .wire_decoder import FrameDecoder
from .wire_frames import (
    ACTUATOR_STATES,
    DETECTORS,
    MAX_FRAME,
    MODES,
    SCHEMA_VERSION,
    TRACK_STATES,
    ActuatorFrame,
    BeamFrame,
    CommandFrame,
    Frame,
    SetpointFrame,
    TrackFrame,
    to_json_dict,
)
from .wire_validate import from_map

__all__ = [
    "SCHEMA_VERSION",
    "MAX_FRAME",
    "TRACK_STATES",
    "DETECTORS",
    "MODES",
    "TrackFrame",
    "CommandFrame",
    "SetpointFrame",
    "BeamFrame",
    "ActuatorFrame",
    "ACTUATOR_STATES",
    "Frame",
    "encode",
    "pack_map",
    "from_map",
    "to_json_dict",
    "FrameDecoder",
]


def pack_map(obj: dict[str, Any]) -> bytes:
    """Pack a plain map (used by the recorder for its own records)."""
    return msgpack.packb(obj, use_bin_type=True)


def encode(frame: Frame) -> bytes:
    """Pack one frame; raises :class:`FrameError` if it would exceed :data:`MAX_FRAME` bytes."""
    data = pack_map(to_json_dict(frame))
    if len(data) > MAX_FRAME:
        raise FrameError(f"{frame.type} frame: expected <= {MAX_FRAME} bytes, found {len(data)}")
    return data
