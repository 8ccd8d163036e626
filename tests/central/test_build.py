"""build_core: the set-point limits from the configuration, and the start-up checks against them."""

from __future__ import annotations

import pytest

from fusion_svc.central.build import build_core
from fusion_svc.config import config_from_dict
from fusion_svc.errors import ConfigError


def _limits(data=None):
    lim = build_core(config_from_dict(data or {})).reference.limits
    return lim.min_mm, lim.max_mm, lim.max_step_mm


def test_default_limits_are_the_simulated_bladders_travel():
    from fusion_svc.sim.plant import BladderPlant

    lo, hi, step = _limits()
    assert (lo, hi) == pytest.approx(BladderPlant().limits_mm)
    assert step == 20.0


@pytest.mark.parametrize(
    "data,expected",
    [
        ({"central": {"setpoint_min_mm": 670.0}}, (670.0, 742.012, 20.0)),
        ({"central": {"setpoint_max_mm": 720.0}}, (662.012, 720.0, 20.0)),
        ({"central": {"setpoint_min_mm": 600, "setpoint_max_mm": 800}}, (600.0, 800.0, 20.0)),
        ({"central": {"setpoint_max_step_mm": 5.0}}, (662.012, 742.012, 5.0)),
        ({"sim": {"travel_mm": 40.0}}, (702.012, 742.012, 20.0)),
        ({"sim": {"rest_mm": 650.0}}, (612.012, 692.012, 20.0)),
    ],
    ids=["min-set", "max-set", "both-set", "step", "sim-travel", "sim-rest"],
)
def test_a_zero_bound_is_derived_a_set_one_is_kept(data, expected):
    assert _limits(data) == pytest.approx(expected, abs=1e-3)


def test_a_set_bound_beyond_the_derived_other_is_refused():
    with pytest.raises(ConfigError, match="set-point limits: expected finite 0 < setpoint_min_mm"):
        _limits({"central": {"setpoint_min_mm": 750.0}})


@pytest.mark.parametrize(
    "data,kw,match",
    [
        (
            {},
            {"ref_mm": 70.0},
            r"^--ref-mm: initial set-point 70 mm is outside the bladder's "
            r"travel: allowed \[662.0, 742.0\] mm",
        ),
        ({}, {"ref_mm": 745.0}, r"^--ref-mm: initial set-point 745 mm is outside"),
        ({"central": {"ref_mm": 70.0}}, {}, r"^central.ref_mm: initial set-point 70 mm"),
        ({}, {"ref_script": "20:-30"}, r"^--ref-script: script item '20:-30' moves -30 mm"),
        (
            {},
            {"ref_mm": 670.0, "ref_script": "5:-10"},
            r"^--ref-script: script item '5:-10': "
            r"set-point 660 mm is outside",
        ),
        (
            {"central": {"setpoint_max_step_mm": 5.0}},
            {"ref_script": "20:-10,40:0"},
            r"^--ref-script: script item '20:-10' .*largest step, 5 mm",
        ),
    ],
    ids=["typo-70", "beyond-zero-flow", "config-ref", "script-step", "script-range", "demo-tight"],
)
def test_start_up_refuses_a_reference_beyond_the_limits_naming_the_option(data, kw, match):
    with pytest.raises(ConfigError, match=match):
        build_core(config_from_dict(data), **kw)


@pytest.mark.parametrize(
    "kw",
    [{}, {"ref_mm": 695.0}, {"ref_script": "20:-10,40:0"}, {"ref_mm": 662.1, "ref_script": "0:0"}],
    ids=["default", "inside", "demo-script", "at-the-edge"],
)
def test_start_up_accepts_a_reference_within_the_limits(kw):
    build_core(config_from_dict({}), **kw)


def test_lqi_refits_its_gain_unless_told_not_to_and_paper_lqg_never_does():
    from fusion_svc.central.control.lqg import LQGController
    from fusion_svc.central.control.lqi import LQIController
    from fusion_svc.central.control.refit import RefitController

    ctrl = build_core(config_from_dict({})).controller
    assert isinstance(ctrl, RefitController) and ctrl.s.band == 1.5 and ctrl.s.window_s == 10.0
    assert ctrl.s.shift_mm == 0.0  # the head's own shift: off unless asked for
    off = build_core(config_from_dict({"central": {"lqi_refit_band": 0}})).controller
    assert isinstance(off, LQIController)
    lqg = build_core(config_from_dict({}), controller="paper-lqg").controller
    assert isinstance(lqg, LQGController)
    # the gain central's status reports (model_gain): the model's until a move refits it
    assert build_core(config_from_dict({})).model_gain() == 1.0
    assert build_core(config_from_dict({}), controller="paper-lqg").model_gain() is None


@pytest.mark.parametrize(
    "data,match",
    [
        ({"lqi_refit_band": 1.0}, "central.lqi_refit_band expected 0 .off. or a finite number > 1"),
        ({"lqi_refit_band": -2.0}, "central.lqi_refit_band"),
        ({"lqi_refit_window_s": 0.5}, "central.lqi_refit_window_s expected 1..60 s, found 0.5"),
        ({"lqi_shift_mm": -1.0}, "central.lqi_shift_mm expected 0 .off. .. 20 mm, found -1.0"),
    ],
)
def test_bad_refit_settings_are_refused_naming_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        config_from_dict({"central": data})
