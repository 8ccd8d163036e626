from pathlib import Path

import pytest

from fusion_svc.config import Config, config_from_dict, load_config
from fusion_svc.errors import ConfigError


def test_defaults_are_the_published_settings():
    c = load_config(None)
    assert c == Config()
    assert c.tracker.sigma_a2 == 2000.0
    assert c.tracker.sensors["xbox360"].R_mm2 == 70.0
    assert c.tracker.sensors["kinect_v2"].R_mm2 == 60.0
    assert (c.central.lqr_q, c.central.lqr_r, c.central.kf_q, c.central.kf_r) == (
        1.0566,
        0.058006,
        0.4511,
        0.01,
    )
    assert c.actuator.watchdog_s == 0.25


def test_file_overrides_keep_other_defaults(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[central]\nsensor_timeout_s = 0.3\n[tracker.sensors.xbox360]\nR_mm2 = 80\n")
    c = load_config(p)
    assert c.central.sensor_timeout_s == 0.3 and c.central.ts_s == 0.048
    assert c.tracker.sensors["xbox360"].R_mm2 == 80.0
    assert c.tracker.sensors["xbox360"].width == 640
    assert c.tracker.sensors["kinect_v2"].R_mm2 == 60.0


@pytest.mark.parametrize(
    "data,match",
    [
        ({"central": {"ts": 0.05}}, "unknown key 'central.ts'"),
        ({"central": {"ts_s": "fast"}}, "central.ts_s expected a number"),
        ({"central": {"ts_s": 5.0}}, "central.ts_s expected 0.001..1 s"),
        ({"central": {"align_wait_s": 0.03}}, "central.align_wait_s expected 0..0.024 s"),
        ({"central": {"align_wait_s": -0.001}}, "central.align_wait_s expected 0..0.024 s"),
        ({"actuator": {"backend": "plc"}}, "actuator.backend expected"),
        ({"tracker": {"sensors": {"webcam": {}}}}, "tracker.sensors expected names"),
        ({"tracker": {"min_neighbors": True}}, "tracker.min_neighbors expected an integer"),
        ({"sim": "x"}, "sim expected a table"),
        ({"central": {"controller": "pid"}}, "central.controller expected 'paper-lqg' or 'lqi'"),
        ({"central": {"tolerance_mm": 0.0}}, "central.tolerance_mm expected a finite number > 0"),
        ({"central": {"settle_s": -1.0}}, "central.settle_s expected a finite number >= 0"),
        ({"central": {"setpoint_min_mm": -1.0}}, "central.setpoint_min_mm expected 0..10000 mm"),
        (
            {"central": {"setpoint_min_mm": 740.0, "setpoint_max_mm": 700.0}},
            r"central.setpoint_min_mm expected < central.setpoint_max_mm \(700.0\)",
        ),
        (
            {"central": {"setpoint_max_step_mm": 0.0}},
            "central.setpoint_max_step_mm expected a finite number > 0 mm",
        ),
    ],
    ids=[
        "unknown",
        "type",
        "range",
        "align-above-half-period",
        "align-negative",
        "choice",
        "sensor-name",
        "bool-as-int",
        "not-table",
        "controller",
        "tolerance",
        "settle",
        "setpoint-min",
        "setpoint-inverted",
        "setpoint-step",
    ],
)
def test_bad_config_names_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        config_from_dict(data)


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[central\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")


def test_config_cannot_be_mutated_after_start():
    import dataclasses

    c = load_config(None)
    with pytest.raises(TypeError):
        c.sim.noise_var_mm2["kinect_v2"] = -1.0
    with pytest.raises(TypeError):
        c.tracker.sensors["xbox360"] = None
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.central.ts_s = 1.0


@pytest.mark.parametrize(
    "central,match",
    [
        (
            {"fusion_slow_var_mm2": {"xbox360": 5.0}},
            "central.fusion_slow_tau_s expected the sensors",
        ),
        (
            {"fusion_slow_var_mm2": {"xbox360": -1.0}, "fusion_slow_tau_s": {"xbox360": 1.0}},
            "central.fusion_slow_var_mm2.xbox360 expected a sensor and > 0",
        ),
        (
            {"fusion_slow_var_mm2": {"webcam": 1.0}, "fusion_slow_tau_s": {"webcam": 1.0}},
            "central.fusion_slow_var_mm2.webcam expected a sensor",
        ),
        (
            {"fusion_slow_var_mm2": {"xbox360": 1.0}, "fusion_slow_tau_s": {"xbox360": "slow"}},
            "central.fusion_slow_tau_s.xbox360 expected a number",
        ),
    ],
    ids=["no-tau", "negative", "not-a-sensor", "not-a-number"],
)
def test_bad_slow_error_settings_name_the_key(central, match):
    with pytest.raises(ConfigError, match=match):
        config_from_dict({"central": central})


def test_testbed_config_loads_and_models_the_cameras_slow_errors():
    from fusion_svc.central.loop import build_core

    c = load_config(Path(__file__).resolve().parents[1] / "config" / "testbed.toml")
    assert c.actuator.backend == "myrio"
    assert set(c.central.fusion_slow_var_mm2) == {"xbox360", "kinect_v2"}
    assert c.central.fusion == "adaptive"
    from fusion_svc.central.fusion.slow import SlowErrorFuser
    from fusion_svc.central.gate.window import WindowDisagreement

    core = build_core(c)
    # central's fusion is wrapped in the bumpless transfer (central.fusion_blend_s > 0)
    assert isinstance(core.fuser.inner, SlowErrorFuser)
    assert isinstance(core.disagreement, WindowDisagreement)


def test_sim_recorded_noise_config_makes_the_testbed_slow_errors():
    root = Path(__file__).resolve().parents[1] / "config"
    sim = load_config(root / "sim-recorded-noise.toml").sim
    central = load_config(root / "testbed.toml").central
    assert dict(sim.noise_slow_var_mm2) == dict(central.fusion_slow_var_mm2)
    assert dict(sim.noise_slow_tau_s) == dict(central.fusion_slow_tau_s)


def test_an_unknown_key_suggests_the_closest_known_one_only_when_close():
    from fusion_svc.config import unknown_key_message

    known = ("fusion", "ts_s", "sensor_timeout_s")
    assert "(did you mean 'fusion'?)" in unknown_key_message("central.fuson", known)
    far = unknown_key_message("central.zzz", known)
    assert "did you mean" not in far and "known: fusion, sensor_timeout_s, ts_s" in far


def test_the_supervisors_policy_is_configured_and_bounded():

    cfg = config_from_dict({"supervisor": {"max_crashes": 40, "start_timeout_s": 60}})
    assert (cfg.supervisor.max_crashes, cfg.supervisor.crash_window_s) == (40, 60.0)
    assert cfg.supervisor.start_timeout_s == 60.0
    with pytest.raises(ConfigError, match=r"supervisor\.max_crashes expected 2\.\.1000, found 1"):
        config_from_dict({"supervisor": {"max_crashes": 1}})
    with pytest.raises(ConfigError, match=r"supervisor\.start_timeout_s"):
        config_from_dict({"supervisor": {"start_timeout_s": 0.5}})
