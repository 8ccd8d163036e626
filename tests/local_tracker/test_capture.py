"""Tests of the capture interface (capture.py) and the sim source (capture_sim.py)."""

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker import capture
from fusion_svc.local_tracker.capture import RGBDFrame, Source, open_source
from fusion_svc.local_tracker.capture_sim import SimSource
from fusion_svc.sim.world import WorldState, WorldWriter, world_path

CFG = Config()


@pytest.mark.parametrize("spec, match", [
    ("webcam", "unknown source .webcam.*valid: sim, sim:SEQUENCE, freenect"),
    ("replay", "replay needs a path"),
    ("depth-log:", "depth-log needs a path"),
    ("sim:", "empty argument"), ("freenect:x", "freenect takes no argument"),
], ids=["unknown", "replay-no-path", "log-no-path", "sim-empty", "freenect-arg"])
def test_bad_specs_are_config_errors(spec, match, tmp_path):
    with pytest.raises(ConfigError, match=match):
        open_source(spec, sensor="xbox360", config=CFG, fifo_dir=tmp_path)


def test_missing_source_module_names_the_source(monkeypatch, tmp_path):
    monkeypatch.setitem(capture.SOURCES, "replay",
                        ("fusion_svc.local_tracker.capture_does_not_exist", "required"))
    with pytest.raises(ConfigError, match="'replay' source is not available"):
        open_source("replay:/x", sensor="xbox360", config=CFG, fifo_dir=tmp_path)


def test_bad_sensor_and_rate(tmp_path):
    with pytest.raises(ConfigError, match="--sensor"):
        open_source("sim", sensor="kinect_v3", config=CFG, fifo_dir=tmp_path)
    with pytest.raises(ConfigError, match="--rate"):
        open_source("sim", sensor="xbox360", config=CFG, fifo_dir=tmp_path, rate_hz=0.0)


def test_sim_source_renders_the_world_truth(tmp_path, caplog):
    src = open_source("sim", sensor="kinect_v2", config=CFG, fifo_dir=tmp_path, rate_hz=500)
    try:
        assert isinstance(src, SimSource) and isinstance(src, Source)
        f = src.read()  # no world file yet: rest depth, one warning
        assert f.truth_mm == CFG.sim.rest_mm
        src.read()
        assert sum("no sim world state" in r.message for r in caplog.records) == 1
        w = WorldWriter(world_path(tmp_path))
        w.write(WorldState(t=1.0, depth_mm=712.5))
        f = src.read()
        assert isinstance(f, RGBDFrame) and f.truth_mm == 712.5
        assert f.colour.shape == (540, 960, 3) and f.depth_mm.shape == (424, 512)
        assert f.z_mm is None and f.colour_to_depth == src.camera.model.colour_to_depth
        w.close()
    finally:
        src.close()


def test_frame_is_frozen():
    f = RGBDFrame(None, None, 1.0, z_mm=700.0)
    with pytest.raises(AttributeError):
        f.z_mm = 1.0  # type: ignore[misc]
    assert f.colour_to_depth == capture.IDENTITY_MAPPING
    assert capture.map_colour_to_depth(10, 20, (0.5, 2.0, 1.0, -3.0)) == (6.0, 37.0)


def test_sim_source_with_a_sequence_applies_its_effects(tmp_path):
    with pytest.raises(ConfigError, match="unknown sequence.*hard"):
        open_source("sim:dark", sensor="xbox360", config=CFG, fifo_dir=tmp_path)
    src = open_source("sim:frozen", sensor="xbox360", config=CFG, fifo_dir=tmp_path,
                      rate_hz=1000)
    try:
        frames = [src.read() for _ in range(42)]
    finally:
        src.close()
    assert src.sequence == "frozen"
    # frame 40 repeats frame 39's images with a new capture time
    assert frames[40].colour is frames[39].colour and frames[40].depth_mm is frames[39].depth_mm
    assert frames[40].t_capture > frames[39].t_capture
    assert not np.array_equal(frames[38].depth_mm, frames[39].depth_mm)
