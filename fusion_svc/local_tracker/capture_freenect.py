"""``--source freenect``: a Kinect Xbox 360 through libfreenect's Python binding.

The binding's synchronous API returns the newest frame of each stream:
``freenect.sync_get_depth(index, format) -> (array, timestamp)`` and
``freenect.sync_get_video(index, format) -> (array, timestamp)``, or None when no device
answers. Its arrays live in libfreenect's ring buffers, which the next call reuses, so every
frame is copied before it is returned (colour also RGB → BGR).

Depth, in order of preference:

``registered``  ``DEPTH_REGISTERED``: mm, already mapped onto the 640×480 colour image
                (libfreenect ≥ 0.2; the default on a real device);
``mm``          ``DEPTH_MM``: mm in the depth camera's own geometry;
``raw11``       ``DEPTH_11BIT``: raw 11-bit disparity ``r`` (2047 = no return), converted here
                with the Kinect-360 disparity model of :mod:`fusion_svc.kinect360`,
                ``z = 1000 / (a r + b)`` mm (the mode used under ``fakenect``, whose dumps
                hold raw disparity and whose Debian 0.5.3 build knows no other depth format).

In ``raw11`` and ``mm`` the depth image is taken as aligned to the colour image
(``colour_to_depth`` = identity): on a real Kinect 360 the two cameras are 25 mm apart, a
parallax of a few pixels at 0.7 m that the eye-window median absorbs; use ``registered`` where
the library has it.

**fakenect.** ``fakenect DUMP python -m fusion_svc tracker --source freenect …`` replays a
dump directory (see :mod:`fusion_svc.sim.dump`) through a stand-in ``libfreenect.so`` put first
on ``LD_LIBRARY_PATH`` (it also sets ``FAKENECT_PATH=DUMP``). Debian's ``libfreenect_sync``
needs ``freenect_camera_to_world``, which that stand-in lacks, so the binding is imported with
lazy symbol binding (``RTLD_LAZY``; the function is never called). When the dump ends, the
stand-in stops delivering frames; under ``FAKENECT_PATH`` a frame that does not arrive within
:data:`FRAME_TIMEOUT_S` therefore ends the stream (``read() → None``), while on a real device it
is a :class:`~fusion_svc.errors.DeviceError` (newer fakenect builds loop the dump unless
``FAKENECT_LOOP=0``; then the stream runs until ``--duration``). If ``DUMP/truth.csv``
exists (written by the dump writer), each frame carries the true depth of its dump frame,
matched by device timestamp.

The blocking binding calls run on a daemon thread (:class:`TimedCaller`), so that a stalled
device cannot hang the loop: :meth:`FreenectSource.read` waits at most :data:`FRAME_TIMEOUT_S`.
A call that timed out stays blocked in the binding; libfreenect's sync API is not thread-safe,
so no further call is made while it is (the source raises
:class:`~fusion_svc.errors.DeviceError`, the tracker exits 1 and its supervisor restarts it).
"""

from __future__ import annotations

import csv
import logging
import os
import sys
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

import numpy as np

from ..config import Config
from ..errors import ConfigError, DeviceError
from ..kinect360 import raw11_to_mm
from .capture import IDENTITY_MAPPING, RGBDFrame

__all__ = [
    "FRAME_TIMEOUT_S",
    "DEPTH_MODES",
    "INSTALL_HINT",
    "TimedCaller",
    "load_binding",
    "select_depth_mode",
    "read_truth",
    "FreenectSource",
    "open_source",
]

log = logging.getLogger(__name__)

#: longest wait for one frame, s (the Kinect delivers one every 33 ms)
FRAME_TIMEOUT_S = 2.0
#: depth modes, best first
DEPTH_MODES = ("registered", "mm", "raw11")
#: what to install when the binding is missing
INSTALL_HINT = (
    "install Debian's libfreenect-dev (and libfreenect-bin for fakenect), then the "
    "'kinect' extra: pip install 'fusion-svc[kinect]' (builds the 'freenect' "
    "binding with Cython and numpy)"
)

_BINDING_FORMAT = {"registered": "DEPTH_REGISTERED", "mm": "DEPTH_MM", "raw11": "DEPTH_11BIT"}


def load_binding() -> ModuleType:
    """Import the ``freenect`` binding (with lazy symbol binding, see the module notes).

    Raises
    ------
    ConfigError
        The binding (or libfreenect itself) is not installed; the message says what to install.
        A missing library is a set-up error, not a device failure: the tracker exits 78 and
        neither the supervisor nor systemd restarts it (a restart cannot install it).
    """
    flags = sys.getdlopenflags()
    try:
        sys.setdlopenflags((flags & ~os.RTLD_NOW) | os.RTLD_LAZY)
        import freenect  # type: ignore[import-not-found]
    except ImportError as exc:
        raise ConfigError(
            f"--source freenect: cannot import the libfreenect binding "
            f"'freenect' ({exc}); {INSTALL_HINT}"
        ) from None
    finally:
        sys.setdlopenflags(flags)
    return freenect


def select_depth_mode(binding: Any, *, fakenect: bool) -> str:
    """The best depth mode the binding offers (see the module notes); ``raw11`` under fakenect.

    Raises
    ------
    DeviceError
        The binding has none of the three depth formats.
    """
    wanted = ("raw11",) if fakenect else DEPTH_MODES
    for mode in wanted:
        if hasattr(binding, _BINDING_FORMAT[mode]):
            return mode
    raise DeviceError(
        f"--source freenect: the binding offers none of the depth formats "
        f"{[_BINDING_FORMAT[m] for m in wanted]}"
    )


def read_truth(path: str | os.PathLike) -> dict[int, float]:
    """``timestamp → truth_mm`` from a dump's ``truth.csv`` (columns ``timestamp``,
    ``truth_mm``); an absent file gives an empty map.

    Raises
    ------
    ConfigError
        The file exists but a row is malformed (names the file and line).
    """
    p = Path(path)
    if not p.exists():
        return {}
    out: dict[int, float] = {}
    with p.open(newline="") as fh:
        reader = csv.DictReader(fh)
        for n, row in enumerate(reader, start=2):
            try:
                out[int(row["timestamp"])] = float(row["truth_mm"])
            except (KeyError, TypeError, ValueError):
                raise ConfigError(
                    f"{p}: line {n}: expected integer 'timestamp' and number "
                    f"'truth_mm', found {row!r}"
                ) from None
    return out


class TimedCaller:
    """Blocking binding calls, one at a time, each on a daemon thread with a timeout.

    A call that does not return within its timeout raises :class:`TimeoutError` and leaves
    its thread blocked in the binding (a daemon thread: it does not keep the process alive).
    While that thread is still blocked, every further call is refused with
    :class:`~fusion_svc.errors.DeviceError`: the bindings are not thread-safe, and a retry
    loop would otherwise pile up one stuck thread (and one concurrent binding call) per
    timeout. If the abandoned call returns after all, ``on_late(result)`` runs on its thread
    (e.g. to give a frame set back to the driver) and calls are accepted again.

    Parameters
    ----------
    name : thread name and the prefix of the error messages
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._lock = threading.Lock()
        self._stuck: threading.Thread | None = None
        self.timeouts = 0

    @property
    def busy(self) -> bool:
        """True while a call that timed out is still blocked in the binding."""
        return self._stuck is not None and self._stuck.is_alive()

    def __call__(
        self,
        fn: Callable[[], Any],
        timeout_s: float,
        *,
        on_late: Callable[[Any], None] | None = None,
    ) -> Any:
        """``fn()``, or :class:`TimeoutError` after ``timeout_s`` seconds.

        Raises
        ------
        DeviceError
            An earlier call timed out and is still blocked in the binding.
        TimeoutError
            ``fn`` did not return within ``timeout_s``.
        """
        if self.busy:
            raise DeviceError(
                f"{self.name}: an earlier call into the binding timed out and "
                "is still blocked; refusing a concurrent call (the binding is not "
                "thread-safe; restart the process)"
            )
        box: list[tuple[bool, Any]] = []
        abandoned = False

        def run() -> None:
            try:
                result: tuple[bool, Any] = (True, fn())
            except BaseException as exc:  # handed back to the caller
                result = (False, exc)
            with self._lock:
                late = abandoned
                if not late:
                    box.append(result)
            if late and result[0] and on_late is not None:
                try:
                    on_late(result[1])
                except Exception as exc:  # noqa: BLE001 — nobody is left to hand it to
                    log.warning("%s: releasing a late result failed: %s", self.name, exc)

        th = threading.Thread(target=run, name=self.name, daemon=True)
        th.start()
        th.join(timeout_s)
        with self._lock:
            if not box:
                abandoned = True
                self._stuck = th
                self.timeouts += 1
                raise TimeoutError(f"{self.name}: no result within {timeout_s} s")
        ok, value = box[0]
        if not ok:
            raise value
        return value


def _check_sensor(sensor: str) -> None:
    if sensor != "xbox360":
        raise ConfigError(
            f"--source freenect drives a Kinect Xbox 360 (--sensor xbox360), "
            f"found --sensor {sensor!r}; a Kinect v2 uses --source freenect2"
        )


class FreenectSource:
    """A Kinect 360 (or a fakenect dump) as a :class:`~.capture.Source`.

    Parameters
    ----------
    binding : the ``freenect`` module (or a stand-in with ``sync_get_depth``,
        ``sync_get_video``, ``sync_stop``, ``VIDEO_RGB`` and the ``DEPTH_*`` constants)
    sensor : must be ``xbox360``
    index : libfreenect device index
    depth_mode : one of :data:`DEPTH_MODES`; None → :func:`select_depth_mode`
    fakenect_path : the dump being replayed (``$FAKENECT_PATH``), or None on a real device
    frame_timeout_s : longest wait for one frame, s
    clock : monotonic time source (``t_capture``)
    """

    def __init__(
        self,
        binding: Any,
        *,
        sensor: str = "xbox360",
        index: int = 0,
        depth_mode: str | None = None,
        fakenect_path: str | os.PathLike | None = None,
        frame_timeout_s: float = FRAME_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        _check_sensor(sensor)
        self.sensor = sensor
        self._b = binding
        self.index = index
        self.fakenect_path = Path(fakenect_path) if fakenect_path else None
        mode = depth_mode or select_depth_mode(binding, fakenect=self.fakenect_path is not None)
        if mode not in DEPTH_MODES:
            raise ConfigError(f"freenect depth mode: expected one of {DEPTH_MODES}, found {mode!r}")
        self.depth_mode = mode
        self._depth_fmt = getattr(binding, _BINDING_FORMAT[mode])
        self._video_fmt = binding.VIDEO_RGB
        self.frame_timeout_s = frame_timeout_s
        self._clock = clock
        self._call = TimedCaller("freenect-grab")
        self._truth = read_truth(self.fakenect_path / "truth.csv") if self.fakenect_path else {}
        self._ended = False
        self._closed = False
        self.frames = 0
        log.info(
            "freenect: device %d, depth mode %s%s",
            index,
            mode,
            f", fakenect dump {self.fakenect_path}" if self.fakenect_path else "",
        )
        # start both streams now: a missing device is reported at start-up, not mid-run
        self._first: RGBDFrame | None = self._grab()

    # ------------------------------------------------------------ capture

    def _grab_raw(self) -> tuple[Any, Any, float]:
        d = self._b.sync_get_depth(self.index, self._depth_fmt)
        t = self._clock()
        if d is None:
            return None, None, t
        v = self._b.sync_get_video(self.index, self._video_fmt)
        # copy out of libfreenect's ring buffers before the next call reuses them
        depth = np.array(d[0], dtype=np.uint16, copy=True)
        colour = None if v is None else np.ascontiguousarray(np.asarray(v[0])[..., ::-1])
        return (depth, int(d[1])), colour, t

    def _grab(self) -> RGBDFrame | None:
        try:
            d, colour, t = self._call(self._grab_raw, self.frame_timeout_s)
        except TimeoutError:
            if self.fakenect_path is not None:
                log.info(
                    "freenect: no frame for %.1f s from fakenect: end of the dump %s",
                    self.frame_timeout_s,
                    self.fakenect_path,
                )
                self._ended = True
                return None
            raise DeviceError(
                f"Kinect 360 (device {self.index}): no frame within "
                f"{self.frame_timeout_s} s (unplugged or stalled?)"
            ) from None
        if d is None:
            raise DeviceError(
                f"Kinect 360 (device {self.index}): libfreenect cannot open it "
                "(not connected, no permission on the USB device — see the udev "
                "rules of libfreenect — or already in use)"
            )
        if colour is None:
            raise DeviceError(f"Kinect 360 (device {self.index}): no colour frame")
        depth, stamp = d
        if self.depth_mode == "raw11":
            depth = raw11_to_mm(depth)
        self.frames += 1
        return RGBDFrame(
            colour=colour,
            depth_mm=depth,
            t_capture=t,
            colour_to_depth=IDENTITY_MAPPING,
            truth_mm=self._truth.get(stamp),
        )

    def read(self) -> RGBDFrame | None:
        """The next frame (blocks until the device delivers one); None at the end of a
        fakenect dump or after :meth:`close`.

        Raises
        ------
        DeviceError
            The device delivers nothing within :attr:`frame_timeout_s`, cannot be opened, or
            an earlier read is still blocked in the binding.
        """
        if self._closed or self._ended:
            return None
        if self._first is not None:
            f, self._first = self._first, None
            return f
        return self._grab()

    def close(self) -> None:
        """Stop libfreenect's capture thread (idempotent; skipped while a read is still
        blocked in the binding, which must not be entered concurrently)."""
        if self._closed:
            return
        self._closed = True
        stop = getattr(self._b, "sync_stop", None)
        if stop is not None and self._call.busy:
            log.warning(
                "freenect: sync_stop skipped: a frame request is still blocked in libfreenect"
            )
        elif stop is not None:
            try:
                self._call(stop, self.frame_timeout_s)
            except TimeoutError:
                log.warning(
                    "freenect: sync_stop did not return within %.1f s", self.frame_timeout_s
                )


def open_source(
    arg: str | None,
    *,
    sensor: str,
    config: Config,
    fifo_dir: str | os.PathLike,
    rate_hz: float | None,
) -> FreenectSource:
    """Factory used by :func:`~.capture.open_source` for ``freenect`` (the device paces
    itself at 30 Hz; ``rate_hz`` is ignored)."""
    if rate_hz is not None:
        log.warning("freenect: --rate %.3g ignored: the Kinect delivers 30 frames/s", rate_hz)
    _check_sensor(sensor)  # before the binding: a bad --sensor is a config error (exit 78)
    return FreenectSource(
        load_binding(), sensor=sensor, fakenect_path=os.environ.get("FAKENECT_PATH") or None
    )
