"""Tests of ``fusion-svc bench tracker`` (fusion_svc/bench/tracker.py), on a tiny run."""

import argparse
import json

import pytest

from fusion_svc.bench import tracker
from fusion_svc.config import Config
from fusion_svc.errors import ConfigError


def _args(tmp_path, **kw):
    p = argparse.ArgumentParser()
    tracker.add_arguments(p)
    argv = [
        "--json",
        str(tmp_path / "out.json"),
        "--frames",
        "10",
        "--naive-frames",
        "2",
        "--sequences",
        "static",
        "--path-frames",
        "12",
    ]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return p.parse_args(argv)


def test_json_has_the_issue_shape(tmp_path):
    assert tracker.run(_args(tmp_path, sensors="xbox360")) == 0
    doc = json.loads((tmp_path / "out.json").read_text())
    assert doc["backend"] == "cpu" and doc["cpu"]
    r = doc["sensors"]["xbox360"]
    for mode in tracker.MODES:
        assert set(r[mode]) >= {"ms_median", "ms_p95", "fps", "detect_rate"}
        assert r[mode]["ms_p95"] >= r[mode]["ms_median"] > 0
        assert 0.0 <= r[mode]["detect_rate"] <= 1.0
    assert r["naive"]["frames"] == 2 and r["roi"]["frames"] == 10 and r["hard_detect_rate"] is None
    assert r["roi_speedup"] > 1.0  # the ROI detector beats the naive search
    assert r["roi"]["detect_rate_by_sequence"]["static"] == 1.0


def test_frame_path_splits_the_sim_render_from_the_trackers_own_cost(tmp_path):
    assert tracker.run(_args(tmp_path, sensors="kinect_v2")) == 0
    r = json.loads((tmp_path / "out.json").read_text())["frame_path"]["kinect_v2"]
    assert r["frames"] == 11  # the start-up frame (inline full search) left out
    assert set(r["cpu_ms"]) == {"render", "tracker"}
    assert set(r["stage_ms"]) == {"render", "detect", "depth", "kf", "frame"}
    for block in (*r["cpu_ms"].values(), *r["stage_ms"].values()):
        assert block["p99"] >= block["p50"] >= 0.0 and block["mean"] >= 0.0
    assert r["cpu_ms"]["render"]["p50"] > 0 and r["cpu_ms"]["tracker"]["p50"] > 0
    assert r["stage_ms"]["detect"]["p50"] > r["stage_ms"]["kf"]["p50"]
    # the first frame's full search is inline; the periodic ones (every 30 frames) are not due
    # in 12 frames, so the worker thread has done (almost) nothing; without the start-up frame
    # no frame had a full search in it
    assert r["cpu_ms"]["tracker"]["p99"] < 10 * r["cpu_ms"]["tracker"]["p50"]
    assert 0.0 <= r["worker_cpu_ms_per_frame"] < r["cpu_ms"]["tracker"]["mean"]
    assert r["wall_ms"]["p99"] >= r["wall_ms"]["p50"] > 0
    assert tracker.run(_args(tmp_path, sensors="kinect_v2", path_frames=0)) == 0
    assert json.loads((tmp_path / "out.json").read_text())["frame_path"] == {}


def test_mode_configs():
    cfg = Config()
    naive, roi = tracker.mode_config("naive", cfg)
    assert (
        naive.tracker.downsample,
        naive.tracker.scale_factor,
        naive.tracker.min_neighbors,
        naive.tracker.min_face_px,
        roi,
    ) == (1.0, 1.1, 2, 30, False)
    assert tracker.mode_config("roi", cfg) == (cfg, True)
    assert tracker.iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(1 / 3)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"sensors": "kinect_v3"}, "--sensors"),
        ({"sequences": "dark"}, "--sequences"),
        ({"backends": "tpu"}, "--backends"),
        ({"frames": 3}, "--frames"),
    ],
    ids=["sensor", "sequence", "backend", "frames"],
)
def test_bad_arguments(tmp_path, kw, match):
    with pytest.raises(ConfigError, match=match):
        tracker.run(_args(tmp_path, **kw))
