"""Tests of the Kinect 360 source (``--source freenect``).

Unit tests drive :class:`FreenectSource` through a stand-in binding object; the integration
test replays a generated dump through the real binding under libfreenect's ``fakenect`` and
skips, with the reason, where either is absent.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.errors import ConfigError, DeviceError
from fusion_svc.kinect360 import RAW11_INVALID, mm_to_raw11, raw11_to_mm
from fusion_svc.local_tracker import capture_freenect as cf
from fusion_svc.local_tracker.capture import IDENTITY_MAPPING
from fusion_svc.sim.dump import write_fakenect_dump


class StandIn:
    """The binding's sync API over a list of (raw depth, rgb) frames; blocks after the last
    one, as the sync layer does when fakenect's dump ends."""

    DEPTH_11BIT, DEPTH_REGISTERED, DEPTH_MM, VIDEO_RGB = 0, 4, 5, 0

    def __init__(self, frames: list[tuple[np.ndarray, np.ndarray]]) -> None:
        self.frames = frames
        self.k = 0
        self.calls: list[tuple[str, int, int]] = []
        self.stopped = 0
        self.never = threading.Event()
        self._depth_buf = np.zeros((480, 640), np.uint16)
        self._video_buf = np.zeros((480, 640, 3), np.uint8)

    def sync_get_depth(self, index: int = 0, fmt: int = 0):
        self.calls.append(("depth", index, fmt))
        if self.k >= len(self.frames):
            self.never.wait(30)
            return None
        # one reused buffer, like libfreenect's ring: callers must copy
        self._depth_buf[...] = self.frames[self.k][0]
        return self._depth_buf, 1000 * self.k

    def sync_get_video(self, index: int = 0, fmt: int = 0):
        self.calls.append(("video", index, fmt))
        self._video_buf[...] = self.frames[self.k][1]
        self.k += 1
        return self._video_buf, 1000 * self.k

    def sync_stop(self) -> None:
        self.stopped += 1
        self.never.set()


def _frames(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for k in range(n):
        raw = np.full((480, 640), 600 + k, np.uint16)
        raw[0, 0] = RAW11_INVALID
        rgb = np.zeros((480, 640, 3), np.uint8)
        rgb[..., 0], rgb[..., 2] = 200, 10 + k  # R, B
        out.append((raw, rgb))
    return out


class Clock:
    def __init__(self) -> None:
        self.t = 50.0

    def __call__(self) -> float:
        self.t += 0.033
        return self.t


def test_frames_are_copied_converted_and_bgr() -> None:
    b = StandIn(_frames(3))
    src = cf.FreenectSource(b, depth_mode="raw11", clock=Clock(), fakenect_path=None)
    f1, f2 = src.read(), src.read()
    # the stand-in reuses its buffers: equal values would mean a missing copy
    assert f1.depth_mm[1, 1] == raw11_to_mm(np.array([600], np.uint16))[0]
    assert f2.depth_mm[1, 1] == raw11_to_mm(np.array([601], np.uint16))[0]
    assert f1.depth_mm[0, 0] == 0  # 2047 = no return → invalid
    assert f1.colour.flags.c_contiguous and f1.colour.dtype == np.uint8
    assert tuple(f1.colour[5, 5]) == (10, 0, 200) and tuple(f2.colour[5, 5]) == (11, 0, 200)
    assert f1.colour_to_depth == IDENTITY_MAPPING and f1.truth_mm is None
    assert f2.t_capture > f1.t_capture
    assert b.calls[0] == ("depth", 0, b.DEPTH_11BIT)
    src.close()
    src.close()
    assert b.stopped == 1 and src.read() is None


def test_registered_mode_passes_mm_through() -> None:
    frames = [(np.full((480, 640), 702, np.uint16), np.zeros((480, 640, 3), np.uint8))]
    b = StandIn(frames + frames)
    src = cf.FreenectSource(b, clock=Clock())
    assert src.depth_mode == "registered"
    assert b.calls[0] == ("depth", 0, b.DEPTH_REGISTERED)
    assert int(src.read().depth_mm[9, 9]) == 702
    src.close()


@pytest.mark.parametrize(
    "formats, fakenect, expected",
    [
        (("DEPTH_11BIT", "DEPTH_REGISTERED", "DEPTH_MM"), False, "registered"),
        (("DEPTH_11BIT", "DEPTH_MM"), False, "mm"),
        (("DEPTH_11BIT",), False, "raw11"),
        (("DEPTH_11BIT", "DEPTH_REGISTERED", "DEPTH_MM"), True, "raw11"),
    ],
    ids=["registered", "mm", "raw-only", "fakenect"],
)
def test_depth_mode_selection(formats, fakenect: bool, expected: str) -> None:
    b = SimpleNamespace(**{f: i for i, f in enumerate(formats)})
    assert cf.select_depth_mode(b, fakenect=fakenect) == expected


def test_end_of_a_fakenect_dump_ends_the_stream_with_truth(tmp_path: Path) -> None:
    (tmp_path / "truth.csv").write_text(
        "t_s,time,timestamp,truth_mm\n0,1.0,0,700.5\n0.03,1.03,1000,701.25\n"
    )
    b = StandIn(_frames(2))
    src = cf.FreenectSource(b, fakenect_path=tmp_path, frame_timeout_s=0.2, clock=Clock())
    assert src.depth_mode == "raw11"
    got = [src.read(), src.read(), src.read()]
    assert [f.truth_mm for f in got[:2]] == [700.5, 701.25]
    assert got[2] is None and src.read() is None
    src.close()


def test_a_stalled_device_is_a_device_error() -> None:
    b = StandIn(_frames(1))
    src = cf.FreenectSource(b, depth_mode="raw11", frame_timeout_s=0.2, clock=Clock())
    assert src.read() is not None
    with pytest.raises(DeviceError, match=r"no frame within 0\.2 s"):
        src.read()
    src.close()


def test_no_device_is_reported_at_open() -> None:
    b = SimpleNamespace(
        DEPTH_11BIT=0,
        VIDEO_RGB=0,
        sync_get_depth=lambda i, f: None,
        sync_get_video=lambda i, f: None,
        sync_stop=lambda: None,
    )
    with pytest.raises(DeviceError, match="cannot open it"):
        cf.FreenectSource(b, clock=Clock())


def test_only_the_xbox360_sensor_is_accepted() -> None:
    with pytest.raises(ConfigError, match="freenect2"):
        cf.FreenectSource(StandIn(_frames(1)), sensor="kinect_v2")


def test_bad_truth_file_names_the_line(tmp_path: Path) -> None:
    (tmp_path / "truth.csv").write_text("t_s,time,timestamp,truth_mm\n0,1,zero,700\n")
    with pytest.raises(ConfigError, match=r"truth\.csv: line 2"):
        cf.read_truth(tmp_path / "truth.csv")


def test_missing_binding_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "freenect", None)  # makes `import freenect` fail
    with pytest.raises(ConfigError, match=r"libfreenect-dev.*fusion-svc\[kinect\]"):
        cf.load_binding()


# ---------------------------------------------------------------- under fakenect


def _fakenect_or_skip() -> str:
    exe = shutil.which("fakenect")
    if exe is None:
        pytest.skip("libfreenect's fakenect is not installed (Debian libfreenect-bin)")
    probe = subprocess.run([sys.executable, "-c", "import freenect"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("the 'freenect' binding is not installed (pip install 'fusion-svc[kinect]')")
    return exe


#: the child's environment: this checkout first; fakenect builds that loop the dump told not to
_ENV = {**os.environ, "FAKENECT_LOOP": "0", "PYTHONPATH": str(Path(cf.__file__).parents[2])}

_READER = r"""
import json, sys
import numpy as np
from fusion_svc.local_tracker import capture_freenect as cf
b = cf.load_binding()
out = []
for _ in range(int(sys.argv[1])):
    d, stamp = b.sync_get_depth(0, b.DEPTH_11BIT)
    d = np.array(d, copy=True)
    out.append({"stamp": int(stamp), "sum": int(d.astype(np.int64).sum()),
                "dtype": str(d.dtype), "shape": list(d.shape)})
print(json.dumps(out))
"""


def _frame_at(t_s: float):
    """A synthetic frame whose depth encodes the time (no sim camera needed)."""
    k = int(round(t_s * 30))
    depth = np.full((480, 640), 650 + 10 * k, np.uint16)
    depth[:, :7] = 0
    colour = np.zeros((480, 640, 3), np.uint8)
    colour[..., 1] = k
    return colour, depth, 650.0 + 10 * k


@pytest.mark.hardware
def test_binding_reads_a_generated_dump_under_fakenect(tmp_path: Path) -> None:
    exe = _fakenect_or_skip()
    write_fakenect_dump(tmp_path / "dump", _frame_at, seconds=0.2, fps=30.0)
    proc = subprocess.run(
        [exe, str(tmp_path / "dump"), sys.executable, "-c", _READER, "4"],
        capture_output=True,
        text=True,
        timeout=30,
        env=_ENV,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    for k, g in enumerate(got):
        raw = mm_to_raw11(_frame_at(k / 30)[1])
        assert (g["stamp"], g["dtype"], g["shape"]) == (k * 2_000_000, "uint16", [480, 640])
        assert g["sum"] == int(raw.astype(np.int64).sum())


@pytest.mark.hardware
def test_source_reads_a_sim_dump_under_fakenect(tmp_path: Path) -> None:
    # Debian's fakenect 0.5.3 segfaults (now and then) in a grab past the end of the dump:
    # read 12 of its 15 frames and stop, as the tracker test stops before the dump ends
    exe = _fakenect_or_skip()
    from fusion_svc.sim.dump import sim_frame_source

    frame_at = sim_frame_source(Config(), amplitude_mm=5.0, period_s=1.0)
    write_fakenect_dump(tmp_path / "dump", frame_at, seconds=0.5, fps=30.0)
    code = (
        "import json\nimport numpy as np\n"
        "from fusion_svc.config import Config\n"
        "from fusion_svc.local_tracker.capture_freenect import open_source\n"
        "s = open_source(None, sensor='xbox360', config=Config(), fifo_dir='.', "
        "rate_hz=None)\n"
        "s.frame_timeout_s = 0.5\n"
        "rows = []\n"
        "while len(rows) < 12 and (f := s.read()) is not None:\n"
        "    w = f.depth_mm[230:250, 310:330]\n"
        "    rows.append([float(np.median(w[w > 0])) if (w > 0).any() else None, "
        "f.truth_mm, f.colour.shape])\n"
        "s.close()\n"
        "print(json.dumps(rows))\n"
    )
    proc = subprocess.run(
        [exe, str(tmp_path / "dump"), sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=30,
        env=_ENV,
    )
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(rows) == 12
    for depth, truth, shape in rows:
        assert shape == [480, 640, 3]
        assert truth is not None  # matched by device timestamp
        if depth is not None:  # None: a simulated dropout
            assert abs(depth - truth) < 20  # one frame's noise at the face centre


# ---------------------------------------------------------------- one binding call at a time


def test_a_stalled_device_leaves_one_blocked_call_and_refuses_more() -> None:
    b = StandIn(_frames(1))
    src = cf.FreenectSource(b, depth_mode="raw11", frame_timeout_s=0.05, clock=Clock())
    src.read()
    errors = []
    for _ in range(5):  # the old loop's retries
        with pytest.raises(DeviceError) as exc:
            src.read()
        errors.append(str(exc.value))
    assert "no frame within 0.05 s" in errors[0]
    assert all("still blocked" in e for e in errors[1:]), errors
    assert sum(c[0] == "depth" for c in b.calls) == 2  # the first grab and the stuck one
    src.close()  # must not enter the binding beside the blocked call
    assert b.stopped == 0
    b.never.set()


def test_timed_caller_accepts_calls_again_once_the_late_one_returned() -> None:
    call = cf.TimedCaller("probe")
    gate, late = threading.Event(), []
    with pytest.raises(TimeoutError, match=r"probe: no result within 0\.02 s"):
        call(lambda: gate.wait(5) and "frame", 0.02, on_late=late.append)
    assert call.busy and call.timeouts == 1
    with pytest.raises(DeviceError, match="probe: .*still blocked"):
        call(lambda: 1, 0.02)
    gate.set()
    for _ in range(100):
        if not call.busy:
            break
        threading.Event().wait(0.01)
    assert late == ["frame"] and call(lambda: 2, 1.0) == 2


def test_timed_caller_hands_back_the_call_s_exception() -> None:
    def fail() -> None:
        raise OSError("usb")

    with pytest.raises(OSError, match="usb"):
        cf.TimedCaller("probe")(fail, 1.0)
