"""The reference depth, its script, and the limits every set-point obeys."""

from __future__ import annotations

import math

import pytest

from fusion_svc.central.control.reference import (
    Reference,
    SetpointLimits,
    check_script,
    parse_ref_script,
)
from fusion_svc.errors import ConfigError, SetpointRefused
from fusion_svc.model import travel_range_mm


def test_script_offsets_relative_to_the_first_fused_depth():
    r = Reference(None, parse_ref_script("40:0, 20:-10"))
    assert r.current_mm == 0.0
    assert r.at(5.0, 701.5) == 701.5  # start: hold the first fused depth
    assert r.at(24.9, 650.0) == 701.5
    assert r.at(25.0, 650.0) == pytest.approx(691.5)
    assert r.at(45.0, 650.0) == pytest.approx(701.5)


def test_absolute_reference():
    r = Reference(690.0, parse_ref_script("1:5"))
    assert r.at(0.0, 720.0) == 690.0 and r.at(1.0, 720.0) == 695.0


@pytest.mark.parametrize(
    "spec",
    ["20", "a:1", "20:-10:3", "-1:5", "3:500"],
    ids=["no-colon", "not-a-number", "three-parts", "negative-time", "huge-offset"],
)
def test_bad_script_names_the_item(spec):
    with pytest.raises(ConfigError, match="--ref-script: item"):
        parse_ref_script(spec)


def test_empty_script():
    assert parse_ref_script("").steps == ()


# ---------------------------------------------------------------- set-point limits

LIMITS = SetpointLimits(min_mm=662.0, max_mm=742.0, max_step_mm=20.0)


@pytest.mark.parametrize(
    "value,current",
    [(700.0, None), (662.0, None), (742.0, None), (695.0, 700.0), (720.0, 700.0), (680.0, 700.0)],
    ids=["inside", "closest-edge", "farthest-edge", "small-step", "step-edge-up", "step-edge-down"],
)
def test_limits_allow_inside_and_at_the_edges(value, current):
    assert LIMITS.check(value, current_mm=current) == value


@pytest.mark.parametrize(
    "value,current,limit,match",
    [
        (70.0, None, "range", r"70 mm is outside the bladder's travel: allowed \[662.0, 742.0\]"),
        (661.9, 670.0, "range", r"661.9 mm is outside .*central.setpoint_min_mm"),
        (742.1, 740.0, "range", r"742.1 mm is outside"),
        (650.5, 700.5, "range", r"650.5 mm is outside"),  # the range is checked first
        (679.9, 700.0, "step", r"moves -20.1 mm from the set-point 700 mm: beyond the largest "),
        (725.0, 700.0, "step", r"\+25.0 mm .*largest step, 20 mm \(central.setpoint_max_step_mm"),
        (math.nan, 700.0, "finite", r"expected a finite depth, found nan"),
    ],
    ids=["typo-70", "below", "above", "far-below", "step-down", "step-up", "nan"],
)
def test_limits_refuse_naming_the_limit_and_the_value(value, current, limit, match):
    with pytest.raises(SetpointRefused, match=match) as e:
        LIMITS.check(value, current_mm=current)
    assert e.value.limit == limit and isinstance(e.value, ValueError)


@pytest.mark.parametrize(
    "kw",
    [
        dict(min_mm=742.0, max_mm=662.0, max_step_mm=20.0),
        dict(min_mm=0.0, max_mm=742.0, max_step_mm=20.0),
        dict(min_mm=662.0, max_mm=math.inf, max_step_mm=20.0),
        dict(min_mm=662.0, max_mm=742.0, max_step_mm=0.0),
    ],
    ids=["inverted", "zero-min", "inf-max", "zero-step"],
)
def test_bad_limits_are_a_config_error(kw):
    with pytest.raises(ConfigError, match="set-point limits"):
        SetpointLimits(**kw)


def test_travel_range_is_the_plants():
    """The formula the defaults use gives the simulated plant's own travel."""
    from fusion_svc.model import PUBLISHED
    from fusion_svc.sim.plant import BladderPlant

    lo, hi = travel_range_mm(
        rest_mm=700.0,
        rest_flow_mA=100.0,
        dc_gain_mm_per_mA=1000 * PUBLISHED.dc_gain_m_per_mA,
        travel_mm=80.0,
    )
    assert (lo, hi) == pytest.approx(BladderPlant().limits_mm)
    assert (lo, hi) == pytest.approx((662.0, 742.0), abs=0.05)


def _started(base=700.0, script="", limits=LIMITS) -> Reference:
    r = Reference(base, parse_ref_script(script), limits=limits)
    r.at(10.0, 700.0)
    return r


def test_change_absolute_and_relative_moves_compose():
    r = _started()
    assert r.change(11.0, ref_mm=695.0) == 695.0 and r.at(11.1, 700.0) == 695.0
    assert r.change(12.0, by_mm=-15.0) == 680.0  # relative to the set-point in force
    assert r.change(13.0, by_mm=+20.0) == 700.0  # a step at the limit
    assert r.at(14.0, 650.0) == 700.0


@pytest.mark.parametrize(
    "kw,limit,match",
    [
        (dict(ref_mm=70.0), "range", "70 mm is outside the bladder's travel"),
        (dict(ref_mm=745.0), "range", "745 mm is outside"),
        (dict(by_mm=-50.0), "range", "650 mm is outside .*, and moves -50.0 mm .*largest step"),
        (dict(by_mm=-25.0), "step", "moves -25.0 mm .*largest step, 20 mm"),
        (dict(ref_mm=725.0), "step", r"moves \+25.0 mm"),
        (dict(by_mm=math.inf), "finite", "expected a finite depth"),
    ],
    ids=["typo", "beyond-travel", "relative-beyond-travel", "relative-step", "abs-step", "inf"],
)
def test_a_refused_change_leaves_the_set_point_as_it_was(kw, limit, match):
    r = _started()
    with pytest.raises(SetpointRefused, match=match) as e:
        r.change(11.0, **kw)
    assert e.value.limit == limit
    assert r.at(11.1, 700.0) == 700.0


def test_a_change_replaces_the_script_from_then_on():
    r = _started(script="5:-10,10:0")
    assert r.at(15.0, 700.0) == 690.0  # the script's raise
    assert r.change(16.0, by_mm=+5.0) == 695.0  # relative to the script's set-point
    assert r.at(20.1, 700.0) == 695.0  # the script's return at 10 s no longer happens
    assert r.at(100.0, 700.0) == 695.0


def test_change_before_the_first_fused_depth():
    free = Reference(None, limits=LIMITS)
    with pytest.raises(SetpointRefused, match="no set-point yet") as e:
        free.change(1.0, ref_mm=700.0)
    assert e.value.limit == "unknown"
    fixed = Reference(700.0, limits=LIMITS)  # an initial set-point is one to move from
    assert fixed.change(1.0, by_mm=-5.0) == 695.0
    assert fixed.at(2.0, 650.0) == 695.0 and fixed.base_mm == 700.0


def test_change_needs_exactly_one_form():
    with pytest.raises(ValueError, match="exactly one of ref_mm, by_mm"):
        _started().change(1.0, ref_mm=700.0, by_mm=1.0)


@pytest.mark.parametrize(
    "spec,base,match",
    [
        ("20:-30", None, r"item '20:-30' moves -30 mm from the offset before it \(0 mm\)"),
        ("20:-10,40:+15", None, r"item '40:15' moves \+25 mm .*largest step, 20 mm"),
        ("5:-20,10:-40,15:-60,20:-80,25:-100", None, r"offsets span -100..0 mm: wider than"),
        ("20:-10", 665.0, r"item '20:-10': set-point 655 mm is outside the bladder's travel"),
        ("0:+50", 700.0, r"item '0:50': set-point 750 mm is outside"),
    ],
    ids=["first-step", "later-step", "span", "base-plus-offset", "at-zero-range"],
)
def test_script_refused_naming_the_item_and_the_limit(spec, base, match):
    with pytest.raises(SetpointRefused, match=match):
        check_script(parse_ref_script(spec), LIMITS, base_mm=base)


@pytest.mark.parametrize(
    "spec,base",
    [("20:-10,40:0", None), ("0:+22", None), ("0:+22", 700.0), ("10:-20,20:-40,30:-60", 730.0)],
    ids=["demo", "initial-offset-is-no-step", "initial-offset-in-range", "walk-in-steps"],
)
def test_scripts_within_the_limits_pass(spec, base):
    check_script(parse_ref_script(spec), LIMITS, base_mm=base)


def test_a_script_that_leaves_the_travel_from_the_first_fused_depth_is_dropped():
    r = Reference(None, parse_ref_script("5:+10"), limits=LIMITS)
    assert r.at(10.0, 738.0) == 738.0  # 738 + 10 = 748 mm: beyond the zero-flow depth
    assert r.script_refusal is not None and "748 mm is outside" in str(r.script_refusal)
    assert r.at(20.0, 738.0) == 738.0  # held at the first fused depth, not clipped to 742
    ok = Reference(None, parse_ref_script("5:+10"), limits=LIMITS)
    assert ok.at(10.0, 700.0) == 700.0 and ok.at(15.0, 700.0) == 710.0
    assert ok.script_refusal is None
