"""Tests of ``fusion-svc calibrate`` (Xbox → v2 depth mapping)."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import pytest

from fusion_svc.config import load_config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker import calibrate as cal
from fusion_svc.wire import TrackFrame, pack_map, to_json_dict

A_TRUE, B_TRUE = 1.02, -15.0


def _frames(
    sensor: str,
    *,
    seed: int,
    n: int = 900,
    t0: float = 100.0,
    amp: float = 25.0,
    outliers: float = 0.03,
    var: float = 1.5,
    recorded=(1.0, 0.0),
):
    """Track frames of a head moving on a sine; the Xbox sees (d − b)/a, through the
    calibration ``recorded`` that was in force."""
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / 30.0 + (0.011 if sensor == "xbox360" else 0.0)
    d_v2 = 700.0 + amp * np.sin(2 * np.pi * t / 7.0)
    d = d_v2 if sensor == "kinect_v2" else recorded[0] * (d_v2 - B_TRUE) / A_TRUE + recorded[1]
    d = d + rng.normal(0.0, np.sqrt(var), n)
    bad = rng.random(n) < outliers
    d[bad] += rng.choice([-1, 1], bad.sum()) * rng.uniform(30, 80, bad.sum())
    states = np.where(np.arange(n) < 20, "warming_up", "tracking")
    return [
        TrackFrame(
            src=f"tracker.{sensor}",
            seq=k,
            t_send=t[k] + 0.002,
            sensor=sensor,
            t_capture=float(t[k]),
            x=(float(d[k]), 0.0),
            P=((var, 0.0), (0.0, 10.0)),
            z=float(d[k]),
            R=60.0,
            K=(0.1, 0.2),
            state=str(states[k]),
            face=(1, 2, 3, 4),
            fps=30.0,
            detector="cpu",
        )
        for k in range(n)
    ]


def _recording(path: Path, **kw) -> Path:
    with path.open("wb") as fh:
        for sensor, seed in (("xbox360", 1), ("kinect_v2", 2)):
            for f in _frames(sensor, seed=seed, **kw):
                fh.write(
                    pack_map(
                        {
                            "pipe": f"track.{sensor}",
                            "t_rx": f.t_send + 0.001,
                            "frame": to_json_dict(f),
                        }
                    )
                )
        fh.write(pack_map({"pipe": "world", "t_rx": 1.0, "frame": {"t": 1.0, "depth_mm": 700.0}}))
    return path


def _run(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    cal.add_arguments(p)
    return cal.run(p.parse_args(argv))


def test_fit_recovers_scale_and_offset_despite_outliers() -> None:
    xb = cal.track_from_frames(map(to_json_dict, _frames("xbox360", seed=1)))
    v2 = cal.track_from_frames(map(to_json_dict, _frames("kinect_v2", seed=2)))
    assert len(xb) == 880  # warming_up frames are left out
    x, y, vx, vy = cal.pair_tracks(xb, v2)
    fit = cal.fit_calibration(x, y, variance_ratio=vy / vx)
    assert fit.scale_fitted and fit.a == pytest.approx(A_TRUE, abs=0.01)
    assert fit.a * 700 + fit.b == pytest.approx(A_TRUE * 700 + B_TRUE, abs=0.5)
    assert 0.85 * fit.pairs < fit.inliers < fit.pairs  # 3 % outliers per track, interpolated
    assert fit.residual_std_mm == pytest.approx(np.sqrt(1.5 + A_TRUE**2 * 1.5), rel=0.2)


def test_ordinary_least_squares_would_be_biased_but_deming_is_not() -> None:
    rng = np.random.default_rng(5)
    truth = rng.uniform(690, 710, 4000)
    x = truth + rng.normal(0, 3.0, truth.size)
    y = A_TRUE * truth + B_TRUE + rng.normal(0, 3.0, truth.size)
    ols_a = np.polyfit(x, y, 1)[0]
    fit = cal.fit_calibration(x, y, variance_ratio=1.0)
    assert ols_a < A_TRUE - 0.1  # attenuation by var(d)/(var(d)+σ²) ≈ 0.77
    assert fit.a == pytest.approx(A_TRUE, abs=0.03)


def test_static_head_fits_the_offset_only() -> None:
    rng = np.random.default_rng(3)
    x = 700 + rng.normal(0, 1.0, 300)
    y = x + 4.0 + rng.normal(0, 1.0, 300)
    fit = cal.fit_calibration(x, y)
    assert not fit.scale_fitted and fit.a == 1.0 and fit.b == pytest.approx(4.0, abs=0.3)


@pytest.mark.parametrize(
    "x, y, match",
    [
        (np.arange(10.0), np.arange(10.0), "at least 30"),
        (np.r_[np.full(50, 700.0), np.full(50, 720.0)], np.full(100, 700.0), "co-vary"),
    ],
    ids=["too-few", "no-common-motion"],
)
def test_unusable_data_is_a_config_error(x, y, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        cal.fit_calibration(x, y)


def test_pairs_need_both_neighbours_within_the_gap() -> None:
    xb = cal.Track(np.array([0.0, 1.0, 1.05]), np.array([1.0, 2.0, 3.0]), np.ones(3))
    v2 = cal.Track(
        np.array([0.0, 0.05, 0.1, 1.02]), np.array([10.0, 20.0, 30.0, 40.0]), np.full(4, 2.0)
    )
    x, y, vx, vy = cal.pair_tracks(xb, v2, max_gap_s=0.1)
    # xbox t=0 → v2 exactly 10; t=1.0 → neighbours 0.1 and 1.02, gap too long; t=1.05 → none
    assert x.tolist() == [1.0] and y.tolist() == [10.0] and (vx, vy) == (1.0, 2.0)


def test_command_writes_the_config_and_keeps_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = _recording(tmp_path / "run.msgpack")
    out = tmp_path / "site.toml"
    out.write_text(
        "# site config\n[central]\nsensor_timeout_s = 0.3\n\n"
        "[tracker.sensors.xbox360]\nR_mm2 = 80.0\ndepth_scale = 1.0\n\n"
        "[tracker.sensors.kinect_v2]\nR_mm2 = 55.0\n"
    )
    assert _run(["--recording", str(rec), "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    cfg = load_config(out)
    xs = cfg.tracker.sensors["xbox360"]
    assert xs.depth_scale == pytest.approx(A_TRUE, abs=0.01)
    assert xs.depth_scale * 700 + xs.depth_offset_mm == pytest.approx(
        A_TRUE * 700 + B_TRUE, abs=0.5
    )
    assert (xs.R_mm2, cfg.tracker.sensors["kinect_v2"].R_mm2) == (80.0, 55.0)
    assert cfg.central.sensor_timeout_s == 0.3 and out.read_text().startswith("# site config")
    assert report["depth_scale"] == xs.depth_scale and report["fit"]["pairs"] > 800


def test_fit_is_composed_with_the_calibration_in_force(tmp_path: Path) -> None:
    rec = _recording(tmp_path / "run.msgpack", recorded=(0.99, 8.0))
    base = tmp_path / "base.toml"
    base.write_text("[tracker.sensors.xbox360]\ndepth_scale = 0.99\ndepth_offset_mm = 8.0\n")
    out = tmp_path / "new.toml"
    assert _run(["--recording", str(rec), "--out", str(out), "--config", str(base)]) == 0
    xs = load_config(out).tracker.sensors["xbox360"]
    assert xs.depth_scale == pytest.approx(A_TRUE, abs=0.01)
    assert xs.depth_scale * 700 + xs.depth_offset_mm == pytest.approx(
        A_TRUE * 700 + B_TRUE, abs=0.5
    )


def test_exported_csvs_give_the_same_fit(tmp_path: Path) -> None:
    paths = []
    for sensor, seed in (("xbox360", 1), ("kinect_v2", 2)):
        p = tmp_path / f"track.{sensor}.csv"
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(
                ["t_rx", "sensor", "t_capture", "x[0]", "x[1]", "P[0][0]", "z", "R", "state"]
            )
            for f in _frames(sensor, seed=seed):
                w.writerow([0, sensor, f.t_capture, f.x[0], f.x[1], f.P[0][0], f.z, f.R, f.state])
        paths.append(str(p))
    out = tmp_path / "c.toml"
    assert _run(["--csv", *paths, "--out", str(out)]) == 0
    assert load_config(out).tracker.sensors["xbox360"].depth_scale == pytest.approx(
        A_TRUE, abs=0.01
    )


def test_dry_run_writes_nothing(tmp_path: Path) -> None:
    rec = _recording(tmp_path / "run.msgpack")
    assert _run(["--recording", str(rec), "--out", str(tmp_path / "x.toml"), "--dry-run"]) == 0
    assert not (tmp_path / "x.toml").exists()


def test_csv_without_the_columns_is_named(tmp_path: Path) -> None:
    p = tmp_path / "a.csv"
    p.write_text("t,depth\n1,700\n")
    with pytest.raises(ConfigError, match=r"a\.csv: expected columns .*missing"):
        cal.track_from_csv(p)


def test_a_config_the_edit_cannot_handle_is_left_alone(tmp_path: Path) -> None:
    p = tmp_path / "inline.toml"
    text = "[tracker]\nsensors = { xbox360 = { R_mm2 = 80.0 } }\n"
    p.write_text(text)
    with pytest.raises(ConfigError, match="by hand"):
        cal.write_calibration(p, 1.01, -3.0)
    assert p.read_text() == text and not list(tmp_path.glob("*.calibrate-tmp"))


def test_write_adds_the_table_when_absent(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[central]\nts_s = 0.05\n")
    cal.write_calibration(p, 1.01, -3.5)
    cfg = load_config(p)
    assert cfg.tracker.sensors["xbox360"].depth_offset_mm == -3.5 and cfg.central.ts_s == 0.05
