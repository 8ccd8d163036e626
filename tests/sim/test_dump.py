"""Tests of the fakenect dump writer and ``fusion-svc sim dump-fakenect``."""

from __future__ import annotations

import csv
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from fusion_svc import kinect360
from fusion_svc.config import Config
from fusion_svc.errors import ConfigError
from fusion_svc.sim import cli as sim_cli
from fusion_svc.sim import dump

# fakenect parses each INDEX line with sscanf("%c-%lf-%u-%*s"): type, time, timestamp
_NAME = re.compile(r"^([dra])-(\d+\.\d{6})-(\d+)\.(pgm|ppm|dump)$")


def _frame_at(t_s: float):
    k = int(round(t_s * 30))
    depth = np.full((480, 640), 700 + k, np.uint16)
    depth[10, 20] = 0
    colour = np.zeros((480, 640, 3), np.uint8)
    colour[..., 0] = 5  # B
    colour[..., 2] = 100 + k  # R
    return colour, depth, 700.0 + k


def test_dump_layout_names_and_index_order(tmp_path: Path) -> None:
    info = dump.write_fakenect_dump(
        tmp_path / "d", _frame_at, seconds=0.1, fps=30.0, start_time=1234.5
    )
    assert info.frames == 3 and info.seconds == pytest.approx(0.1)
    lines = (tmp_path / "d" / "INDEX.txt").read_text().splitlines()
    assert [ln[0] for ln in lines] == ["d", "r", "a"] * 3
    parsed = [_NAME.match(ln) for ln in lines]
    assert all(parsed), lines
    times = [float(m.group(2)) for m in parsed[::3]]
    np.testing.assert_allclose(times, [1234.5, 1234.5 + 1 / 30, 1234.5 + 2 / 30], atol=1e-6)
    assert [int(m.group(3)) for m in parsed[::3]] == [0, 2_000_000, 4_000_000]
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == sorted(
        lines + ["INDEX.txt", "truth.csv"]
    )


def test_depth_file_is_raw_disparity_little_endian(tmp_path: Path) -> None:
    dump.write_fakenect_dump(tmp_path, _frame_at, seconds=1 / 30)
    pgm = next(tmp_path.glob("d-*.pgm")).read_bytes()
    header = b"P5 640 480 65535\n"
    assert pgm.startswith(header) and len(pgm) == len(header) + 640 * 480 * 2
    raw = np.frombuffer(pgm[len(header) :], dtype="<u2").reshape(480, 640)
    assert raw[10, 20] == 2047  # invalid depth → no return
    assert raw[0, 0] == kinect360.mm_to_raw11(np.array([700.0]))[0]
    assert abs(float(kinect360.raw11_depth_mm(raw[0, 0])) - 700.0) < 1.0


def test_colour_file_is_rgb(tmp_path: Path) -> None:
    dump.write_fakenect_dump(tmp_path, _frame_at, seconds=1 / 30)
    ppm = next(tmp_path.glob("r-*.ppm")).read_bytes()
    header = b"P6 640 480 255\n"
    assert ppm.startswith(header) and len(ppm) == len(header) + 640 * 480 * 3
    assert tuple(ppm[len(header) : len(header) + 3]) == (100, 0, 5)


def test_accelerometer_file_is_a_raw_tilt_state() -> None:
    data = dump.accel_dump((1, -2, 819), tilt_angle=-3, tilt_status=4)
    assert len(data) == 12  # sizeof(freenect_raw_tilt_state) on x86-64
    assert struct.unpack("<hhhbxi", data) == (1, -2, 819, -3, 4)


def test_truth_csv_rows_match_the_frames(tmp_path: Path) -> None:
    dump.write_fakenect_dump(tmp_path, _frame_at, seconds=0.1)
    with (tmp_path / "truth.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["truth_mm"]) for r in rows] == [700.0, 701.0, 702.0]
    assert [int(r["timestamp"]) for r in rows] == [0, 2_000_000, 4_000_000]
    assert float(rows[2]["t_s"]) == pytest.approx(2 / 30, abs=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"seconds": 0.0}, "seconds"),
        ({"seconds": 1.0, "fps": 0.0}, "fps"),
        ({"seconds": 1.0, "start_time": 0.0}, "start_time"),
    ],
    ids=["no-length", "no-rate", "zero-start"],
)
def test_bad_arguments_are_config_errors(tmp_path: Path, kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        dump.write_fakenect_dump(tmp_path, _frame_at, **kwargs)


def test_refuses_to_overwrite_a_dump(tmp_path: Path) -> None:
    dump.write_fakenect_dump(tmp_path, _frame_at, seconds=1 / 30)
    with pytest.raises(ConfigError, match="already holds a dump"):
        dump.write_fakenect_dump(tmp_path, _frame_at, seconds=1 / 30)


@pytest.mark.parametrize(
    "bad, match",
    [
        (
            lambda t: (np.zeros((480, 640, 3), np.uint8), np.zeros((424, 512), np.uint16), None),
            "depth_mm",
        ),
        (
            lambda t: (np.zeros((480, 640), np.uint8), np.zeros((480, 640), np.uint16), None),
            "colour",
        ),
    ],
    ids=["v2-sized-depth", "grey-colour"],
)
def test_frames_of_the_wrong_shape_are_refused(tmp_path: Path, bad, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dump.write_fakenect_dump(tmp_path, bad, seconds=1 / 30)
    assert not (tmp_path / "INDEX.txt").exists()


def test_sim_frames_follow_the_sine_with_registered_depth() -> None:
    frame_at = dump.sim_frame_source(Config(), amplitude_mm=10.0, period_s=2.0)
    c0, d0, z0 = frame_at(0.0)
    c1, d1, z1 = frame_at(0.5)
    assert c0.shape == (480, 640, 3) and d0.shape == (480, 640) and d0.dtype == np.uint16
    assert z0 == pytest.approx(700.0) and z1 == pytest.approx(710.0)
    centre = d1[230:250, 310:330]
    assert abs(float(np.median(centre[centre > 0])) - z1) < 15


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"amplitude_mm": -1.0}, "amplitude"),
        ({"period_s": 0.0}, "period"),
        ({"warm_s": -1.0}, "warm"),
        ({"base_mm": 300.0}, "outside"),
    ],
    ids=["amplitude", "period", "warm", "too-near"],
)
def test_sim_source_refuses_bad_motion(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        dump.sim_frame_source(Config(), **kwargs)


def test_cli_writes_a_dump(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    p = argparse.ArgumentParser()
    sim_cli.add_arguments(p)
    args = p.parse_args(
        ["dump-fakenect", str(tmp_path / "out"), "--seconds", "0.1", "--amplitude-mm", "0"]
    )
    assert sim_cli.run(args) == 0
    assert len((tmp_path / "out" / "INDEX.txt").read_text().splitlines()) == 9
    assert "3/3 frames" in capsys.readouterr().err


def test_cli_without_a_sub_command_is_a_config_error() -> None:
    import argparse

    p = argparse.ArgumentParser()
    sim_cli.add_arguments(p)
    with pytest.raises(ConfigError, match="dump-fakenect"):
        sim_cli.run(p.parse_args([]))
