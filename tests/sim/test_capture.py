"""Tests of the simulated camera source (fusion_svc/sim/capture.py), opened as the tracker opens
it: by its ``--source`` spec through the capture registry."""

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker.capture import RGBDFrame, Source, open_source
from fusion_svc.sim.capture import SimSource
from fusion_svc.sim.world import WorldState, WorldWriter, world_path

CFG = Config()


def test_sim_source_renders_the_world_truth(tmp_path, caplog):
    src = open_source("sim", sensor="kinect_v2", config=CFG, fifo_dir=tmp_path, rate_hz=500)
    try:
        assert isinstance(src, SimSource) and isinstance(src, Source)
        f = src.read()  # no world file yet: no valid depth at all (never a made-up one)
        assert f.truth_mm is None and not f.depth_mm.any() and f.colour is not None
        src.read()
        assert sum("no sim world state" in r.message for r in caplog.records) == 1
        assert src.counters() == {"world_read_failures": 0, "world_missing": 2}
        w = WorldWriter(world_path(tmp_path))
        w.write(WorldState(t=1.0, depth_mm=712.5))
        f = src.read()
        assert isinstance(f, RGBDFrame) and f.truth_mm == 712.5
        assert f.colour.shape == (540, 960, 3) and f.depth_mm.shape == (424, 512)
        assert f.z_mm is None and f.colour_to_depth == src.camera.model.colour_to_depth
        assert f.depth_mm.any() and src.counters()["world_missing"] == 2
        w.close()
    finally:
        src.close()


def test_sim_source_with_a_sequence_applies_its_effects(tmp_path):
    with pytest.raises(ConfigError, match="unknown sequence.*hard"):
        open_source("sim:dark", sensor="xbox360", config=CFG, fifo_dir=tmp_path)
    w = WorldWriter(world_path(tmp_path))
    w.write(WorldState(t=1.0, depth_mm=705.0))
    src = open_source("sim:frozen", sensor="xbox360", config=CFG, fifo_dir=tmp_path, rate_hz=1000)
    try:
        frames = [src.read() for _ in range(42)]
    finally:
        src.close()
        w.close()
    assert src.sequence == "frozen"
    # frame 40 repeats frame 39's images with a new capture time
    assert frames[40].colour is frames[39].colour and frames[40].depth_mm is frames[39].depth_mm
    assert frames[40].t_capture > frames[39].t_capture
    assert not np.array_equal(frames[38].depth_mm, frames[39].depth_mm)
