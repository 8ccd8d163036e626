"""The capture interface: one RGB-D frame type, one source protocol, one factory.

Every camera path (the simulator, libfreenect, libfreenect2, a recorded sequence, a depth log)
is a :class:`Source` whose :meth:`~Source.read` returns :class:`RGBDFrame` values at the
source's own pace. The tracker loop only sees this interface.

Sources are chosen by a spec string (``--source``):

=================  ==============================================================
``sim[:SEQ]``      the simulated camera (:mod:`fusion_svc.sim.capture`), paced at
                   ``SensorConfig.fps``; ``SEQ`` adds a scripted sequence's effects (``sim:hard``)
``freenect``       Kinect 360 through libfreenect (:mod:`.capture_freenect`)
``freenect2``      Kinect v2 through libfreenect2 (:mod:`.capture_freenect2`)
``replay:PATH``    a sequence recorded with ``--save-frames`` (:mod:`.capture_replay`)
``depth-log:PATH`` one depth (mm) per line, straight into the filter (:mod:`.capture_depthlog`)
=================  ==============================================================

Each source module exposes ``open_source(arg, *, sensor, config, fifo_dir, rate_hz) -> Source``
(``arg`` is the text after ``:``, or None) and is imported only when asked for, by the module
name in :data:`SOURCES`: that is how the tracker reaches the simulator without importing it.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..config import Config
from ..errors import ConfigError

__all__ = [
    "RGBDFrame",
    "Source",
    "Counted",
    "SOURCES",
    "IDENTITY_MAPPING",
    "open_source",
    "map_colour_to_depth",
]

#: ``colour_to_depth`` of a depth image registered to (and the same size as) the colour image
IDENTITY_MAPPING = (1.0, 1.0, 0.0, 0.0)

#: spec prefix → (module, its ``:ARG``: ``"none"`` | ``"optional"`` | ``"required"``)
SOURCES: dict[str, tuple[str, str]] = {
    "sim": ("fusion_svc.sim.capture", "optional"),
    "freenect": ("fusion_svc.local_tracker.capture_freenect", "none"),
    "freenect2": ("fusion_svc.local_tracker.capture_freenect2", "none"),
    "replay": ("fusion_svc.local_tracker.capture_replay", "required"),
    "depth-log": ("fusion_svc.local_tracker.capture_depthlog", "required"),
}


@dataclass(frozen=True, slots=True)
class RGBDFrame:
    """One captured frame.

    Attributes
    ----------
    colour : (H, W, 3) uint8 BGR, or None (a measurement-only source)
    depth_mm : (h, w) uint16, mm, 0 = invalid; or None
    t_capture : float, s, ``time.monotonic()`` when the frame was captured
    colour_to_depth : (s_x, s_y, o_x, o_y): the depth pixel of colour pixel (x, y) is
        ``(s_x·x + o_x, s_y·y + o_y)``; :data:`IDENTITY_MAPPING` for registered depth
    z_mm : float or None, mm: a depth measured by the source itself (e.g. a depth log); when
        set, ``colour`` and ``depth_mm`` are None and the vision stages are bypassed
    truth_mm : float or None, mm, the true depth (simulator only; for tests and benchmarks)
    """

    colour: np.ndarray | None
    depth_mm: np.ndarray | None
    t_capture: float
    colour_to_depth: tuple[float, float, float, float] = IDENTITY_MAPPING
    z_mm: float | None = None
    truth_mm: float | None = None


@runtime_checkable
class Counted(Protocol):
    """A source that counts its own trouble (the sim camera's world reads): the tracker puts
    :meth:`counters` into its status file as ``source_counters``."""

    def counters(self) -> dict[str, int]: ...


@runtime_checkable
class Source(Protocol):
    """A frame source. ``read`` paces itself at the source's rate (it blocks until the next
    frame is due or available) and returns None at the end of the stream; ``close`` releases
    the device or file (idempotent)."""

    sensor: str

    def read(self) -> RGBDFrame | None: ...

    def close(self) -> None: ...


def map_colour_to_depth(
    x: float, y: float, mapping: tuple[float, float, float, float]
) -> tuple[float, float]:
    """Depth-image pixel of colour pixel ``(x, y)``: ``(s_x·x + o_x, s_y·y + o_y)``."""
    sx, sy, ox, oy = mapping
    return sx * x + ox, sy * y + oy


def _parse(spec: str) -> tuple[str, str | None]:
    name, sep, arg = spec.partition(":")
    if name not in SOURCES:
        raise ConfigError(
            f"--source: unknown source {spec!r} (valid: sim, sim:SEQUENCE, "
            "freenect, freenect2, replay:PATH, depth-log:PATH)"
        )
    takes = SOURCES[name][1]
    if takes == "required" and not (sep and arg):
        raise ConfigError(f"--source: {name} needs a path, e.g. {name}:PATH; found {spec!r}")
    if takes == "none" and sep:
        raise ConfigError(f"--source: {name} takes no argument, found {spec!r}")
    if takes == "optional" and sep and not arg:
        raise ConfigError(f"--source: {name}: empty argument after ':' in {spec!r}")
    return name, (arg or None)


def open_source(
    spec: str,
    *,
    sensor: str,
    config: Config,
    fifo_dir: str | os.PathLike,
    rate_hz: float | None = None,
) -> Source:
    """Open the source named by ``spec`` for ``sensor``.

    Parameters
    ----------
    spec : ``sim[:SEQUENCE]`` | ``freenect`` | ``freenect2`` | ``replay:PATH`` |
        ``depth-log:PATH``
    sensor : ``xbox360`` | ``kinect_v2``
    config : the process's :class:`~fusion_svc.config.Config`
    fifo_dir : the pipe directory (the simulator reads the world state there)
    rate_hz : pace override, Hz (None: the source's own rate, e.g. ``SensorConfig.fps``)

    Raises
    ------
    ConfigError
        Unknown spec, a missing/extra ``:ARG``, or a source whose module is not installed.
    """
    name, arg = _parse(spec)
    if sensor not in config.tracker.sensors:
        raise ConfigError(
            f"--sensor: expected one of {tuple(config.tracker.sensors)}, found {sensor!r}"
        )
    if rate_hz is not None and not (0 < rate_hz <= 1000):
        raise ConfigError(f"--rate: expected 0 < rate <= 1000 Hz, found {rate_hz!r}")
    module = SOURCES[name][0]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        raise ConfigError(
            f"--source {spec}: the {name!r} source is not available in this "
            f"build (module {module} is missing)"
        ) from None
    return mod.open_source(arg, sensor=sensor, config=config, fifo_dir=fifo_dir, rate_hz=rate_hz)
