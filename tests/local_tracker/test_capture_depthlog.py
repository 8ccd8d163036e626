"""Tests of the depth-log source (``--source depth-log:PATH``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker import capture
from fusion_svc.local_tracker.capture_depthlog import (
    DepthLogSource,
    parse_depth_log,
    read_depth_log,
)
from tests.conftest import shared_data
from tests.local_tracker.fakeclock import FakeClock


@pytest.mark.parametrize(
    "text, expected",
    [
        ("650\n652\n", [650.0, 652.0]),
        ("\n\n 9.9853e+02\n\n\n1.0e3 \n", [998.53, 1000.0]),
        ("700\r\n0\r\n701\r\n", [700.0, 0.0, 701.0]),
    ],
    ids=["plain", "blank-lines-and-exponents", "crlf-and-dropout"],
)
def test_parse_accepts_the_log_formats(text: str, expected: list[float]) -> None:
    np.testing.assert_allclose(parse_depth_log(text.splitlines()), expected)


@pytest.mark.parametrize(
    "text, line, found",
    [
        ("650\nabc\n", 2, "abc"),
        ("650\n\n\n651 652\n", 4, "651 652"),
        ("nan\n", 1, "nan"),
        ("-5\n", 1, "-5"),
        ("1e6\n", 1, "1e6"),
    ],
    ids=["word", "two-numbers", "nan", "negative", "too-far"],
)
def test_parse_names_file_and_line_of_a_bad_value(text: str, line: int, found: str) -> None:
    with pytest.raises(ConfigError, match=rf"log\.csv: line {line}: .*{found!r}"):
        parse_depth_log(text.splitlines(), name="log.csv")


def test_parse_refuses_an_empty_log() -> None:
    with pytest.raises(ConfigError, match="at least one depth"):
        parse_depth_log(["", "  "], name="e.csv")


def test_read_names_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.csv: cannot read"):
        read_depth_log(tmp_path / "missing.csv")


def test_source_paces_at_the_rate_with_nominal_timestamps() -> None:
    clock = FakeClock()
    src = DepthLogSource(
        np.array([650.0, 0.0, 652.0]),
        sensor="kinect_v2",
        rate_hz=20.0,
        clock=clock,
        sleep=clock.sleep,
    )
    frames = [src.read() for _ in range(3)]
    assert src.read() is None
    assert [f.z_mm for f in frames] == [650.0, None, 652.0]
    assert all(f.colour is None and f.depth_mm is None for f in frames)
    np.testing.assert_allclose([f.t_capture for f in frames], [100.0, 100.05, 100.1])
    np.testing.assert_allclose(clock.sleeps, [0.05, 0.05])


def test_a_late_reader_gets_every_sample_stamped_when_delivered() -> None:
    clock = FakeClock()
    src = DepthLogSource(
        np.arange(1.0, 5.0) + 700, sensor="xbox360", rate_hz=10.0, clock=clock, sleep=clock.sleep
    )
    src.read()
    clock.t += 0.35  # the loop stalled for 3.5 periods
    frames = [src.read() for _ in range(3)]
    assert [f.z_mm for f in frames] == [702.0, 703.0, 704.0]  # nothing dropped
    # t_capture is the delivery time, never a deadline in the past
    np.testing.assert_allclose([f.t_capture for f in frames], [100.35, 100.45, 100.55])
    np.testing.assert_allclose(clock.sleeps, [0.1, 0.1])


def test_close_ends_the_stream() -> None:
    clock = FakeClock()
    src = DepthLogSource(np.array([700.0, 701.0]), sensor="xbox360", clock=clock, sleep=clock.sleep)
    src.close()
    src.close()
    assert src.read() is None


def test_capture_factory_opens_a_depth_log(tmp_path: Path) -> None:
    p = tmp_path / "d.csv"
    p.write_text("700\n\n701\n")
    src = capture.open_source(
        f"depth-log:{p}", sensor="xbox360", config=Config(), fifo_dir=tmp_path, rate_hz=1000.0
    )
    try:
        assert isinstance(src, capture.Source)
        assert [src.read().z_mm, src.read().z_mm, src.read()] == [700.0, 701.0, None]
    finally:
        src.close()


@pytest.mark.parametrize(
    "name, rows",
    [
        ("v2_raw_face_depth_mm.csv", 1063),
        ("xbox_raw_face_depth_mm.csv", 4489),
        ("depth_points_a_mm.csv", None),
    ],
    ids=["v2", "xbox", "blank-lines"],
)
def test_real_static_logs_parse(name: str, rows: int | None) -> None:
    path = shared_data("sensor_logs", "static", name)
    z = read_depth_log(path)
    if rows is not None:
        assert z.shape == (rows,)
    valid = z[z > 0]
    assert 500.0 < float(np.median(valid)) < 1500.0
