"""Tests of the RGB-D recording format: :class:`FrameSaver` and ``--source replay:PATH``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker import capture
from fusion_svc.local_tracker import capture_replay as cr
from fusion_svc.local_tracker.capture import RGBDFrame
from fusion_svc.local_tracker.frame_saver import FrameSaver
from tests.local_tracker.fakeclock import FakeClock


def _frames(times: list[float]) -> list[RGBDFrame]:
    rng = np.random.default_rng(7)
    out = []
    for k, t in enumerate(times):
        colour = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
        depth = rng.integers(0, 4000, (42, 51), dtype=np.uint16)
        out.append(RGBDFrame(colour, depth, t, (0.8, 0.88, 1.5, -2.0), truth_mm=700.0 + k))
    return out


def _record(directory: Path, frames: list[RGBDFrame], **kw) -> FrameSaver:
    saver = FrameSaver(directory, sensor="kinect_v2", **kw)
    try:
        for f in frames:
            assert saver.save(f)
    finally:
        saver.close()
    return saver


def test_round_trip_keeps_images_mapping_and_truth(tmp_path: Path) -> None:
    frames = _frames([10.0, 10.05, 10.1])
    saver = _record(tmp_path / "rec", frames)
    assert (saver.saved, saver.dropped) == (3, 0)
    clock = FakeClock(500.0)
    src = cr.ReplaySource(tmp_path / "rec", sensor="kinect_v2", clock=clock, sleep=clock.sleep)
    got = [src.read() for _ in range(3)]
    assert src.read() is None
    for a, b in zip(frames, got, strict=True):
        np.testing.assert_array_equal(a.colour, b.colour)
        np.testing.assert_array_equal(a.depth_mm, b.depth_mm)
        assert b.colour_to_depth == a.colour_to_depth and b.truth_mm == a.truth_mm
    # paced by the recorded intervals, re-based on the replay's own clock
    np.testing.assert_allclose([f.t_capture for f in got], [500.0, 500.05, 500.1])
    np.testing.assert_allclose(clock.sleeps, [0.05, 0.05])


def test_rate_overrides_the_recorded_intervals(tmp_path: Path) -> None:
    _record(tmp_path, _frames([0.0, 1.0, 5.0]))
    clock = FakeClock(500.0)
    src = cr.ReplaySource(
        tmp_path, sensor="kinect_v2", rate_hz=10.0, clock=clock, sleep=clock.sleep
    )
    np.testing.assert_allclose([src.read().t_capture for _ in range(3)], [500.0, 500.1, 500.2])


def test_measurement_only_frames_round_trip(tmp_path: Path) -> None:
    saver = FrameSaver(tmp_path, sensor="xbox360")
    saver.save(RGBDFrame(None, None, 3.0, z_mm=701.5))
    saver.close()
    f = cr.ReplaySource(tmp_path, sensor="xbox360").read()
    assert f.colour is None and f.depth_mm is None and f.z_mm == 701.5


def test_archives_are_plain_npz(tmp_path: Path) -> None:
    frames = _frames([1.0])
    _record(tmp_path, frames)
    with np.load(tmp_path / "000000.npz") as z:
        assert sorted(z.files) == ["colour", "depth_mm", "t_capture"]
        assert float(z["t_capture"]) == 1.0
    doc = json.loads((tmp_path / "index.json").read_text())
    assert (doc["format"], doc["version"], doc["sensor"]) == ("fusion-svc-rgbd", 1, "kinect_v2")


def test_a_recording_without_its_index_still_replays(tmp_path: Path) -> None:
    _record(tmp_path, _frames([2.0, 2.5]))
    (tmp_path / "index.json").unlink()
    sensor, entries = cr.load_index(tmp_path)
    assert sensor is None and [e["t_capture"] for e in entries] == [2.0, 2.5]


def _index(tmp_path: Path, frames: list, **doc) -> Path:
    for e in frames:
        if isinstance(e, dict) and isinstance(e.get("file"), str):
            (tmp_path / e["file"]).write_bytes(b"")
    body = {"format": cr.FORMAT, "version": cr.VERSION, "frames": frames} | doc
    (tmp_path / "index.json").write_text(json.dumps(body))
    return tmp_path


@pytest.mark.parametrize(
    "frames, doc, match",
    [
        ([], {}, "no frames"),
        (
            [{"file": "a.npz", "t_capture": 1.0}, {"file": "b.npz", "t_capture": 0.5}],
            {},
            r"frames\[1\]\.t_capture 0\.5 s is before",
        ),
        ([{"file": "../x.npz", "t_capture": 1.0}], {}, r"frames\[0\]\.file"),
        ([{"file": "a.npz", "t_capture": "soon"}], {}, r"frames\[0\]\.t_capture"),
        (
            [{"file": "a.npz", "t_capture": 1.0, "colour_to_depth": [1, 1]}],
            {},
            "colour_to_depth expected 4 numbers",
        ),
        ([{"file": "a.npz", "t_capture": 1.0}], {"version": 9}, "expected version 1"),
        ([{"file": "a.npz", "t_capture": 1.0}], {"format": "other"}, "expected format"),
    ],
    ids=["empty", "backwards", "path-escape", "bad-time", "bad-mapping", "version", "format"],
)
def test_bad_indexes_are_named(tmp_path: Path, frames: list, doc: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        cr.load_index(_index(tmp_path, frames, **doc))


def test_missing_frame_file_is_named(tmp_path: Path) -> None:
    _index(tmp_path, [{"file": "a.npz", "t_capture": 1.0}])
    (tmp_path / "a.npz").unlink()
    with pytest.raises(ConfigError, match="'a.npz'.*missing"):
        cr.load_index(tmp_path)


def test_corrupt_frame_is_named(tmp_path: Path) -> None:
    (tmp_path / "a.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match=r"cannot read frame .*a\.npz"):
        cr.load_frame(tmp_path / "a.npz")


def test_an_unreadable_frame_is_skipped_counted_and_logged_once(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    _record(tmp_path, _frames([1.0, 1.05, 1.1, 1.15]))
    (tmp_path / "000001.npz").write_bytes(b"garbage")
    (tmp_path / "000002.npz").write_bytes(b"garbage")
    clock = FakeClock(500.0)
    src = cr.ReplaySource(tmp_path, sensor="kinect_v2", clock=clock, sleep=clock.sleep)
    got = [src.read() for _ in range(3)]
    assert [f.truth_mm for f in got[:2]] == [700.0, 703.0] and got[2] is None
    assert src.bad == 2
    # the skipped frames keep their place in the recorded timeline
    np.testing.assert_allclose([f.t_capture for f in got[:2]], [500.0, 500.15])
    warnings = [r for r in caplog.records if "unreadable" in r.getMessage()]
    assert len(warnings) == 1 and "000001.npz" in warnings[0].getMessage()


def test_a_late_reader_gets_frames_stamped_when_delivered(tmp_path: Path) -> None:
    _record(tmp_path, _frames([1.0, 1.1, 1.2, 1.3]))
    clock = FakeClock(500.0)
    src = cr.ReplaySource(tmp_path, sensor="kinect_v2", clock=clock, sleep=clock.sleep)
    src.read()
    clock.t += 0.45  # the loop stalled for 4.5 frame intervals
    times = [src.read().t_capture for _ in range(3)]
    np.testing.assert_allclose(times, [500.45, 500.55, 500.65])  # never in the past
    assert src.pacer.skipped == 3


def test_wrong_sensor_is_refused(tmp_path: Path) -> None:
    _record(tmp_path, _frames([0.0]))
    with pytest.raises(ConfigError, match="recorded by 'kinect_v2'"):
        cr.ReplaySource(tmp_path, sensor="xbox360")


def test_capture_factory_opens_a_replay(tmp_path: Path) -> None:
    _record(tmp_path / "r", _frames([0.0, 0.001]))
    src = capture.open_source(
        f"replay:{tmp_path / 'r'}",
        sensor="kinect_v2",
        config=Config(),
        fifo_dir=tmp_path,
        rate_hz=None,
    )
    try:
        assert isinstance(src, capture.Source) and src.read() is not None
    finally:
        src.close()
    assert src.read() is None
