"""Tests of the capture interface (fusion_svc/local_tracker/capture.py).

The sim source itself is tested in tests/sim/test_capture.py."""

import pytest

from fusion_svc.config import Config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker import capture
from fusion_svc.local_tracker.capture import RGBDFrame, open_source

CFG = Config()


@pytest.mark.parametrize(
    "spec, match",
    [
        ("webcam", "unknown source .webcam.*valid: sim, sim:SEQUENCE, freenect"),
        ("replay", "replay needs a path"),
        ("depth-log:", "depth-log needs a path"),
        ("sim:", "empty argument"),
        ("freenect:x", "freenect takes no argument"),
    ],
    ids=["unknown", "replay-no-path", "log-no-path", "sim-empty", "freenect-arg"],
)
def test_bad_specs_are_config_errors(spec, match, tmp_path):
    with pytest.raises(ConfigError, match=match):
        open_source(spec, sensor="xbox360", config=CFG, fifo_dir=tmp_path)


def test_missing_source_module_names_the_source(monkeypatch, tmp_path):
    monkeypatch.setitem(
        capture.SOURCES, "replay", ("fusion_svc.local_tracker.capture_does_not_exist", "required")
    )
    with pytest.raises(ConfigError, match="'replay' source is not available"):
        open_source("replay:/x", sensor="xbox360", config=CFG, fifo_dir=tmp_path)


def test_bad_sensor_and_rate(tmp_path):
    with pytest.raises(ConfigError, match="--sensor"):
        open_source("sim", sensor="kinect_v3", config=CFG, fifo_dir=tmp_path)
    with pytest.raises(ConfigError, match="--rate"):
        open_source("sim", sensor="xbox360", config=CFG, fifo_dir=tmp_path, rate_hz=0.0)


def test_frame_is_frozen():
    f = RGBDFrame(None, None, 1.0, z_mm=700.0)
    with pytest.raises(AttributeError):
        f.z_mm = 1.0  # type: ignore[misc]
    assert f.colour_to_depth == capture.IDENTITY_MAPPING
    assert capture.map_colour_to_depth(10, 20, (0.5, 2.0, 1.0, -3.0)) == (6.0, 37.0)
