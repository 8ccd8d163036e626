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
