"""Tests of the Kinect v2 source (``--source freenect2``) against a stand-in pylibfreenect2.

The stand-in reproduces the binding's surface that the adapter uses (device enumeration and
opening, the listener's wait/release, ``Registration.apply`` filling the caller's frames,
``Frame.asarray``), with a registration that is known exactly, so the adapter's conversion,
copying and geometry can be checked.
"""

from __future__ import annotations

import sys
import threading
from enum import IntEnum
from types import SimpleNamespace

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.errors import ConfigError, DeviceError
from fusion_svc.local_tracker import capture
from fusion_svc.local_tracker import capture_freenect2 as cf2
from fusion_svc.local_tracker.capture import IDENTITY_MAPPING


class FrameType(IntEnum):
    Color = 1
    Ir = 2
    Depth = 4


class Frame:
    def __init__(self, width: int, height: int, bpp: int, data: np.ndarray | None = None):
        self.width, self.height, self.bpp = width, height, bpp
        self.data = data

    def asarray(self, dtype=None) -> np.ndarray:
        assert dtype is None or self.data.dtype == dtype
        return self.data


class Registration:
    """Registration with a known result: undistorted = depth + 1 mm (where > 0), registered
    colour =
    the colour's top-left 424×512 corner, bigdepth = depth scaled up 2×/2.5× (+inf gaps)."""

    def __init__(self, ir, colour) -> None:
        assert (ir, colour) == ("ir-params", "colour-params")

    def apply(self, rgb, depth, undistorted, registered, enable_filter=True, bigdepth=None):
        assert (rgb.width, rgb.height, depth.width, depth.height) == (1920, 1080, 512, 424)
        undistorted.data = np.where(depth.data > 0, depth.data + np.float32(1.0), depth.data)
        registered.data = rgb.data[:424, :512].copy()
        if bigdepth is not None:
            big = np.full((1082, 1920), np.inf, np.float32)
            big[1:1081] = depth.data[0, 0]
            big[1:1081, ::7] = np.inf  # columns no depth pixel maps to
            bigdepth.data = big


class Listener:
    def __init__(self, types: int, sets: list[dict[str, Frame]]) -> None:
        assert types == FrameType.Color | FrameType.Depth
        self.sets = sets
        self.released: list[dict[str, Frame]] = []
        self.never = threading.Event()

    def waitForNewFrame(self):
        if not self.sets:
            self.never.wait(30)
        return self.sets.pop(0)

    def release(self, frames) -> None:
        # libfreenect2 reuses the buffers after release: wipe them, as a real device might
        for f in frames.values():
            f.data[...] = 0
        self.released.append(frames)


def _sets(n: int) -> list[dict[str, Frame]]:
    out = []
    for k in range(n):
        rgb = np.zeros((1080, 1920, 4), np.uint8)
        rgb[..., 0], rgb[..., 2] = 30 + k, 200  # B, R
        depth = np.full((424, 512), 700.25 + k, np.float32)
        depth[0, 1] = np.nan
        depth[0, 2] = 0.0
        out.append({"color": Frame(1920, 1080, 4, rgb), "depth": Frame(512, 424, 4, depth)})
    return out


def _binding(n: int = 3, *, devices: int = 1):
    state = SimpleNamespace(listener=None, device=None, pipelines=[])

    class Device:
        def __init__(self) -> None:
            self.calls: list[str] = []

        def setColorFrameListener(self, listener) -> None:
            self.calls.append("colour-listener")

        def setIrAndDepthFrameListener(self, listener) -> None:
            self.calls.append("depth-listener")

        def start(self) -> None:
            self.calls.append("start")

        def stop(self) -> None:
            self.calls.append("stop")
            state.listener.never.set()

        def close(self) -> None:
            self.calls.append("close")

        def getIrCameraParams(self):
            return "ir-params"

        def getColorCameraParams(self):
            return "colour-params"

    class Freenect2:
        def enumerateDevices(self) -> int:
            return devices

        def getDeviceSerialNumber(self, i: int) -> str:
            return f"SER{i}"

        def openDevice(self, serial, pipeline=None):
            state.opened = (serial, pipeline)
            state.device = Device()
            return state.device

    def listener(types):
        state.listener = Listener(types, _sets(n))
        return state.listener

    class CpuPacketPipeline:
        def __init__(self) -> None:
            state.pipelines.append("cpu")

    mod = SimpleNamespace(
        Freenect2=Freenect2,
        SyncMultiFrameListener=listener,
        FrameType=FrameType,
        Registration=Registration,
        Frame=Frame,
        CpuPacketPipeline=CpuPacketPipeline,
    )
    return mod, state


def test_colour_geometry_scales_registers_and_copies() -> None:
    b, st = _binding()
    src = cf2.Freenect2Source(b, colour_size=(960, 540))
    f1, f2 = src.read(), src.read()
    assert st.opened[0] == "SER0" and st.pipelines == ["cpu"]
    assert st.device.calls == ["colour-listener", "depth-listener", "start"]
    assert f1.colour.shape == (540, 960, 3) and f1.colour.flags.c_contiguous
    assert f1.depth_mm.shape == (540, 960) and f1.depth_mm.dtype == np.uint16
    assert f1.colour_to_depth == IDENTITY_MAPPING
    # values survive the listener's release (copies), and differ per frame
    assert tuple(f1.colour[9, 9]) == (30, 0, 200) and tuple(f2.colour[9, 9]) == (31, 0, 200)
    valid = f1.depth_mm[f1.depth_mm > 0]
    assert set(valid.tolist()) == {700}
    assert (f1.depth_mm == 0).any()  # the +inf gaps are invalid, not huge
    assert len(st.listener.released) == 2
    src.close()
    src.close()
    assert st.device.calls[-2:] == ["stop", "close"] and src.read() is None


def test_depth_geometry_gives_registered_colour_and_undistorted_depth() -> None:
    b, _ = _binding()
    src = cf2.Freenect2Source(b, geometry="depth")
    f = src.read()
    assert f.colour.shape == (424, 512, 3) and f.depth_mm.shape == (424, 512)
    assert int(f.depth_mm[5, 5]) == 701  # 700.25 + 1 (the stand-in's undistortion), rounded
    assert f.depth_mm[0, 1] == 0 and f.depth_mm[0, 2] == 0  # NaN and 0 → invalid
    src.close()


@pytest.mark.parametrize(
    "values, expected",
    [
        ([700.4, 700.6, 0.0, -3.0], [700, 701, 0, 0]),
        ([np.inf, np.nan, 70000.0, 65535.0], [0, 0, 0, 65535]),
    ],
    ids=["round-and-invalid", "non-finite-and-range"],
)
def test_depth_to_uint16(values: list[float], expected: list[int]) -> None:
    out = cf2.depth_to_uint16(np.array(values, np.float32))
    assert out.dtype == np.uint16 and out.tolist() == expected


def test_no_device_is_a_device_error() -> None:
    b, _ = _binding(devices=0)
    with pytest.raises(DeviceError, match="finds no device"):
        cf2.Freenect2Source(b)


def test_a_stalled_device_is_a_device_error() -> None:
    b, _ = _binding(n=1)
    src = cf2.Freenect2Source(b, frame_timeout_s=0.2)
    src.read()
    with pytest.raises(DeviceError, match=r"no frame within 0\.2 s"):
        src.read()
    src.close()


def test_a_late_frame_set_is_released_and_no_second_wait_starts() -> None:
    b, st = _binding(n=1)
    src = cf2.Freenect2Source(b, frame_timeout_s=0.05)
    src.read()
    with pytest.raises(DeviceError, match="no frame within"):
        src.read()
    with pytest.raises(DeviceError, match="still blocked"):
        src.read()  # refused: no second wait on the listener
    late = _sets(1)[0]
    st.listener.sets.append(late)
    st.listener.never.set()  # the device delivers after all
    for _ in range(100):
        if st.listener.released[-1] is late:
            break
        threading.Event().wait(0.01)
    assert st.listener.released[-1] is late  # the abandoned set went back to the listener
    src.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sensor": "xbox360"}, "--source freenect"),
        ({"geometry": "fisheye"}, "geometry"),
        ({"colour_size": (4000, 540)}, "colour size"),
        ({"pipeline": "vulkan"}, "pipeline"),
    ],
    ids=["sensor", "geometry", "size", "pipeline"],
)
def test_bad_options_are_config_errors(kwargs: dict, match: str) -> None:
    b, _ = _binding()
    with pytest.raises(ConfigError, match=match):
        cf2.Freenect2Source(b, **kwargs)


def test_a_pipeline_missing_from_the_build_is_named() -> None:
    b, _ = _binding()
    with pytest.raises(DeviceError, match="OpenCLPacketPipeline"):
        cf2.Freenect2Source(b, pipeline="opencl")


def test_missing_binding_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pylibfreenect2", None)
    with pytest.raises(ConfigError, match="pip install pylibfreenect2"):
        cf2.load_binding()


def test_factory_uses_the_configured_colour_size(monkeypatch: pytest.MonkeyPatch) -> None:
    b, _ = _binding()
    monkeypatch.setattr(cf2, "load_binding", lambda: b)
    src = capture.open_source("freenect2", sensor="kinect_v2", config=Config(), fifo_dir=".")
    try:
        assert src.read().colour.shape == (540, 960, 3)
    finally:
        src.close()
