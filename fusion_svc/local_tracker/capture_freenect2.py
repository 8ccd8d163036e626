"""``--source freenect2``: a Kinect v2 through libfreenect2's Python binding (pylibfreenect2).

Per frame: ``SyncMultiFrameListener.waitForNewFrame()`` gives the colour frame (1920×1080
BGRX, uint8) and the depth frame (512×424 float32, mm); ``Registration.apply`` (libfreenect2's
calibrated mapping, from the device's own IR and colour camera parameters) turns them into

- ``undistorted``: the depth frame with the lens distortion removed (512×424 float32 mm),
- ``registered``: the colour of each depth pixel (512×424 BGRX),
- ``bigdepth``: the depth of each colour pixel (1920×1082 float32 mm; rows 1..1080 are the
  colour rows; columns no depth pixel maps to stay empty, +inf).

Two geometries are offered (``geometry=``):

``colour`` (default)  colour scaled to the configured ``SensorConfig`` size (960×540) and
                      ``bigdepth`` cropped to 1080 rows and sampled to the same size
                      (nearest) — the face is large enough for the Haar cascades, and depth is
                      registered to it: ``colour_to_depth`` = identity;
``depth``             ``registered`` colour with ``undistorted`` depth, both 512×424,
                      identity mapping (cheaper; the face is ~75 px wide at 0.7 m).

Depth pixels that are not finite or ≤ 0 become 0 (invalid); all images are copies, so the
listener's frames are released before :meth:`Freenect2Source.read` returns. The blocking wait
runs on a daemon thread with a timeout (the binding's wait has none;
:class:`~.capture_freenect.TimedCaller`): a wait that timed out is never joined by a second one,
and if it returns after all, its frame set is released on that thread (a
``SyncMultiFrameListener`` holding an unreleased set takes no new frames).
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any, Callable

import cv2
import numpy as np

from ..config import Config
from ..errors import ConfigError, DeviceError
from .capture import IDENTITY_MAPPING, RGBDFrame
from .capture_freenect import FRAME_TIMEOUT_S, TimedCaller

__all__ = [
    "GEOMETRIES",
    "PIPELINES",
    "INSTALL_HINT",
    "load_binding",
    "depth_to_uint16",
    "Freenect2Source",
    "open_source",
]

log = logging.getLogger(__name__)

GEOMETRIES = ("colour", "depth")
#: packet pipelines (depth decoding back ends), in the order ``auto`` tries them
PIPELINES = {
    "cuda": "CudaPacketPipeline",
    "opengl": "OpenGLPacketPipeline",
    "opencl": "OpenCLPacketPipeline",
    "cpu": "CpuPacketPipeline",
}
INSTALL_HINT = (
    "build and install libfreenect2 (github.com/OpenKinect/libfreenect2; set "
    "LIBFREENECT2_INSTALL_PREFIX), then pip install pylibfreenect2"
)
_DEPTH_W, _DEPTH_H = 512, 424
_COLOUR_W, _COLOUR_H = 1920, 1080


def load_binding() -> Any:
    """Import ``pylibfreenect2``.

    Raises
    ------
    ConfigError
        The binding (or libfreenect2) is not installed; the message says what to install
        (a set-up error: exit 78, not restarted, see :func:`.capture_freenect.load_binding`).
    """
    try:
        import pylibfreenect2  # type: ignore[import-not-found]
    except ImportError as exc:
        raise ConfigError(
            f"--source freenect2: cannot import the libfreenect2 binding "
            f"'pylibfreenect2' ({exc}); {INSTALL_HINT}"
        ) from None
    return pylibfreenect2


def depth_to_uint16(depth: np.ndarray) -> np.ndarray:
    """float32 mm depth → uint16 mm (a new array); non-finite, ≤ 0 or > 65535 → 0."""
    d = np.asarray(depth, dtype=np.float32)
    ok = np.isfinite(d) & (d > 0) & (d <= 65535)
    return np.where(ok, np.rint(np.where(ok, d, 0)), 0).astype(np.uint16)


def _pipeline(binding: Any, name: str) -> Any:
    """The packet pipeline ``name`` (``auto``: the first the binding was built with)."""
    wanted = tuple(PIPELINES) if name == "auto" else (name,)
    if name != "auto" and name not in PIPELINES:
        raise ConfigError(
            f"freenect2 pipeline: expected auto or one of {tuple(PIPELINES)}, found {name!r}"
        )
    for key in wanted:
        cls = getattr(binding, PIPELINES[key], None)
        if cls is None:
            continue
        try:
            return cls()
        except Exception as exc:  # noqa: BLE001 — e.g. no GL context: try the next one
            log.info("freenect2: %s unavailable (%s)", PIPELINES[key], exc)
    raise DeviceError(
        f"freenect2: no packet pipeline among {[PIPELINES[k] for k in wanted]} "
        "works with this pylibfreenect2 build"
    )


def _check_sensor(sensor: str) -> None:
    if sensor != "kinect_v2":
        raise ConfigError(
            f"--source freenect2 drives a Kinect v2 (--sensor kinect_v2), "
            f"found --sensor {sensor!r}; a Kinect 360 uses --source freenect"
        )


class Freenect2Source:
    """A Kinect v2 as a :class:`~.capture.Source`.

    Parameters
    ----------
    binding : the ``pylibfreenect2`` module, or a stand-in with ``Freenect2``,
        ``SyncMultiFrameListener``, ``FrameType``, ``Registration``, ``Frame`` and a packet
        pipeline class
    sensor : must be ``kinect_v2``
    colour_size : (width, height) of the colour image in geometry ``colour``, px
    geometry : one of :data:`GEOMETRIES`
    serial : device serial number; None → the first device
    pipeline : ``auto`` or a key of :data:`PIPELINES`
    frame_timeout_s : longest wait for one frame, s
    clock : monotonic time source (``t_capture``)

    Raises
    ------
    DeviceError
        No Kinect v2 found, or it cannot be opened.
    ConfigError
        A bad sensor, geometry or size.
    """

    def __init__(
        self,
        binding: Any,
        *,
        sensor: str = "kinect_v2",
        colour_size: tuple[int, int] = (960, 540),
        geometry: str = "colour",
        serial: str | None = None,
        pipeline: str = "auto",
        frame_timeout_s: float = FRAME_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        _check_sensor(sensor)
        if geometry not in GEOMETRIES:
            raise ConfigError(
                f"freenect2 geometry: expected one of {GEOMETRIES}, found {geometry!r}"
            )
        w, h = colour_size
        if not (16 <= w <= _COLOUR_W and 16 <= h <= _COLOUR_H):
            raise ConfigError(
                f"freenect2: colour size expected within 16..1920 × 16..1080 px, "
                f"found {colour_size!r}"
            )
        self.sensor = sensor
        self.geometry = geometry
        self.colour_size = (int(w), int(h))
        self.frame_timeout_s = frame_timeout_s
        self._b = binding
        self._clock = clock
        self._closed = False
        self.frames = 0
        self._wait_call = TimedCaller("freenect2-wait")
        self._close_call = TimedCaller("freenect2-close")
        self._fn = binding.Freenect2()
        n = self._fn.enumerateDevices()
        if n <= 0:
            raise DeviceError(
                "Kinect v2: libfreenect2 finds no device (USB 3 connected and "
                "powered? udev rules of libfreenect2 installed?)"
            )
        self.serial = serial or self._fn.getDeviceSerialNumber(0)
        self._device = self._fn.openDevice(self.serial, pipeline=_pipeline(binding, pipeline))
        if self._device is None:
            raise DeviceError(f"Kinect v2: cannot open device {self.serial!r}")
        ft = binding.FrameType
        self._listener = binding.SyncMultiFrameListener(ft.Color | ft.Depth)
        self._device.setColorFrameListener(self._listener)
        self._device.setIrAndDepthFrameListener(self._listener)
        self._device.start()
        self._registration = binding.Registration(
            self._device.getIrCameraParams(), self._device.getColorCameraParams()
        )
        self._undistorted = binding.Frame(_DEPTH_W, _DEPTH_H, 4)
        self._registered = binding.Frame(_DEPTH_W, _DEPTH_H, 4)
        self._bigdepth = (
            binding.Frame(_COLOUR_W, _COLOUR_H + 2, 4) if geometry == "colour" else None
        )
        log.info(
            "freenect2: device %s, geometry %s%s",
            self.serial,
            geometry,
            f" at {w}x{h}" if geometry == "colour" else "",
        )

    # ------------------------------------------------------------ capture

    def _wait(self) -> Any:
        return self._listener.waitForNewFrame()

    def _convert(self, frames: Any) -> tuple[np.ndarray, np.ndarray]:
        """Register, convert and copy one frame set (the listener's frames are then free)."""
        colour, depth = frames["color"], frames["depth"]
        self._registration.apply(
            colour, depth, self._undistorted, self._registered, bigdepth=self._bigdepth
        )
        if self.geometry == "depth":
            bgr = np.ascontiguousarray(self._registered.asarray(np.uint8)[:, :, :3])
            d = depth_to_uint16(self._undistorted.asarray(np.float32))
            return bgr, d
        w, h = self.colour_size
        bgrx = colour.asarray()
        if (w, h) != (_COLOUR_W, _COLOUR_H):
            bgrx = cv2.resize(bgrx, (w, h), interpolation=cv2.INTER_AREA)
        bgr = cv2.cvtColor(bgrx, cv2.COLOR_BGRA2BGR)  # a new, contiguous array
        big = self._bigdepth.asarray(np.float32)[1 : _COLOUR_H + 1]
        if (w, h) != (_COLOUR_W, _COLOUR_H):
            big = cv2.resize(big, (w, h), interpolation=cv2.INTER_NEAREST)
        return bgr, depth_to_uint16(big)

    def read(self) -> RGBDFrame | None:
        """The next registered frame (blocks until the device delivers one); None after
        :meth:`close`.

        Raises
        ------
        DeviceError
            No frame within :attr:`frame_timeout_s`, or an earlier wait is still blocked.
        """
        if self._closed:
            return None
        try:
            frames = self._wait_call(
                self._wait, self.frame_timeout_s, on_late=self._listener.release
            )
        except TimeoutError:
            raise DeviceError(
                f"Kinect v2 {self.serial}: no frame within "
                f"{self.frame_timeout_s} s (unplugged or stalled?)"
            ) from None
        t = self._clock()
        try:
            bgr, depth = self._convert(frames)
        finally:
            self._listener.release(frames)
        self.frames += 1
        return RGBDFrame(colour=bgr, depth_mm=depth, t_capture=t, colour_to_depth=IDENTITY_MAPPING)

    def close(self) -> None:
        """Stop and close the device (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for step in (self._device.stop, self._device.close):
            try:
                self._close_call(step, self.frame_timeout_s)
            except (TimeoutError, RuntimeError) as exc:  # DeviceError is a RuntimeError
                log.warning("freenect2: %s failed: %s", step.__name__, exc)


def open_source(
    arg: str | None,
    *,
    sensor: str,
    config: Config,
    fifo_dir: str | os.PathLike,
    rate_hz: float | None,
) -> Freenect2Source:
    """Factory used by :func:`~.capture.open_source` for ``freenect2`` (the device paces
    itself at 30 Hz; ``rate_hz`` is ignored)."""
    if rate_hz is not None:
        log.warning("freenect2: --rate %.3g ignored: the Kinect v2 delivers 30 frames/s", rate_hz)
    _check_sensor(sensor)  # before the binding: a bad --sensor is a config error (exit 78)
    sc = config.tracker.sensors[sensor]
    return Freenect2Source(load_binding(), sensor=sensor, colour_size=(sc.width, sc.height))
