"""The bumpless transfer (:mod:`fusion_svc.central.fusion.blend`): a change of the fused
cameras moves the depth by a bounded amount per tick, the offset is gone after ``blend_s``,
a real head move passes through, and P is the wrapped method's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_svc.central.fusion import BlendedFuser, FusedEstimate, make_fuser
from fusion_svc.central.fusion.adaptive import AdaptiveFuser
from fusion_svc.central.fusion.naive import NaiveFuser
from fusion_svc.config import config_from_dict
from fusion_svc.errors import ConfigError

TS = 0.048
BOTH = ("kinect_v2", "xbox360")
V2 = ("kinect_v2",)
#: the step the switch makes: the two sets' estimates differ by this (the cameras' slow errors)
STEP = 1.6


class SetDependentFuser:
    """A fusion method whose depth is ``head(t)`` plus a per-set error: ``0`` with both
    cameras, ``-STEP`` with the v2 alone. P is a fixed, recognisable matrix."""

    def __init__(self, head=lambda t: 700.0, rate=lambda t: 0.0, errors=None) -> None:
        self.head, self.rate = head, rate
        self.errors = errors or {BOTH: 0.0, V2: -STEP}
        self.late: dict[str, int] = {}
        self.P = np.array([[0.37, 0.02], [0.02, 0.9]])

    def add(self, frame) -> None:
        pass

    def estimate(self, t, sensors):
        s = tuple(sorted(sensors))
        if not s:
            return None
        x = np.array([self.head(t) + self.errors[s], self.rate(t)])
        return FusedEstimate(t, x, self.P.copy(), s, t - 0.03)

    def diagnostics(self):
        return {"noise_R_mm2": None, "cross_cov": None}


def _run(fuser, sets, t0=100.0):
    """The depth at each tick ``t0 + k·TS`` with the sensors ``sets(k)``."""
    return np.array([fuser.estimate(t0 + k * TS, sets(k)).x[0] for k in range(200)])


def _leaves_at(k_leave):
    return lambda k: BOTH if k < k_leave else V2


def test_with_blend_0_the_method_is_not_wrapped_and_a_camera_leaving_steps_the_depth():
    assert isinstance(make_fuser("naive", sigma_a2=1.0, blend_s=0.0), NaiveFuser)
    assert isinstance(make_fuser("naive", sigma_a2=1.0, blend_s=0.5).inner, NaiveFuser)
    d = _run(SetDependentFuser(), _leaves_at(50))
    assert abs(np.diff(d)).max() == pytest.approx(STEP)


@pytest.mark.parametrize("blend_s", [0.5, 1.0, 2.0])
def test_a_camera_leaving_moves_the_depth_at_most_step_over_blend_per_tick(blend_s):
    f = BlendedFuser(SetDependentFuser(), blend_s=blend_s)
    d = _run(f, _leaves_at(50))
    bound = STEP * TS / blend_s
    assert abs(np.diff(d)).max() <= bound + 1e-9
    assert abs(np.diff(d)).max() >= 0.9 * bound  # it does move: the offset decays
    assert f.switches == 1 and f.blended == 1


def test_the_offset_is_gone_after_blend_s_and_the_estimate_is_the_methods_again():
    inner = SetDependentFuser()
    f = BlendedFuser(inner, blend_s=1.0)
    t0, k_leave = 100.0, 50
    d = _run(f, _leaves_at(k_leave), t0=t0)
    t = t0 + TS * np.arange(200)
    t_switch = t0 + k_leave * TS
    # at the switch, no step: the depth is where it was (the offset is the whole step)
    assert d[k_leave] == pytest.approx(d[k_leave - 1])
    # then linear: half the step left half way
    half = k_leave + int(round(0.5 / TS))
    assert d[half] - (700.0 - STEP) == pytest.approx(STEP * (1 - (t[half] - t_switch)), abs=1e-9)
    after = t >= t_switch + 1.0
    np.testing.assert_array_equal(d[after], 700.0 - STEP)  # exactly the method's: offset 0
    assert f.offset_mm == 0.0


def test_a_camera_rejoining_is_blended_too():
    f = BlendedFuser(SetDependentFuser(), blend_s=1.0)
    d = _run(f, lambda k: V2 if 20 <= k < 120 else BOTH)
    assert abs(np.diff(d)).max() <= STEP * TS / 1.0 + 1e-9
    assert f.switches == 2 and f.blended == 2


def test_a_switch_during_a_blend_starts_from_where_the_estimate_is():
    f = BlendedFuser(SetDependentFuser(), blend_s=1.0)
    d = _run(f, lambda k: V2 if 50 <= k < 60 else BOTH)  # back after 10 ticks
    assert abs(np.diff(d)).max() <= STEP * TS / 1.0 + 1e-9
    np.testing.assert_array_equal(d[-10:], 700.0)


def test_a_real_head_move_passes_through_in_full():
    """A 10 mm raise at 5 mm/s while the camera leaves: after the blend the depth is the
    method's exactly; during it, each tick's movement is the head's plus the offset's decay,
    never less: the blend removes the step, not the motion."""

    def head(t):
        return 700.0 - 5.0 * min(max(t - 101.0, 0.0), 2.0)

    def rate(t):
        return -5.0 if 101.0 < t < 103.0 else 0.0

    inner = SetDependentFuser(head, rate)
    f = BlendedFuser(inner, blend_s=1.0)
    k_leave = 30  # 101.44 s: mid-move
    d = _run(f, _leaves_at(k_leave))
    raw = np.array(
        [inner.estimate(100.0 + k * TS, _leaves_at(k_leave)(k)).x[0] for k in range(200)]
    )
    t = 100.0 + TS * np.arange(200)
    moved, head_moved = np.diff(d), np.diff(raw)
    tick = np.arange(1, 200)
    during = (tick > k_leave) & (t[1:] <= t[k_leave] + 1.0)
    # the depth's movement on every tick but the switch = the head's + the offset's decay
    np.testing.assert_allclose(moved[during], head_moved[during] - STEP * TS / 1.0, atol=0.02)
    after = t >= t[k_leave] + 1.0
    np.testing.assert_allclose(d[after], raw[after], atol=1e-9)
    assert d[-1] == pytest.approx(690.0 - STEP)  # the whole raise, ending where the method is


def test_the_covariance_is_the_methods_unchanged():
    inner = SetDependentFuser()
    f = BlendedFuser(inner, blend_s=1.0)
    for k in range(80):
        est = f.estimate(100.0 + k * TS, _leaves_at(40)(k))
        np.testing.assert_array_equal(est.P, inner.P)  # never shrunk (nor inflated)
    assert f.diagnostics()["fusion_blend"]["blended"] == 1


def test_a_step_larger_than_the_limit_passes_through_unblended():
    f = BlendedFuser(SetDependentFuser(errors={BOTH: 0.0, V2: -5.0}), blend_s=1.0, max_step_mm=3.0)
    d = _run(f, _leaves_at(50))
    assert abs(np.diff(d)).max() == pytest.approx(5.0)
    assert f.unblended == 1 and f.blended == 0 and f.offset_mm == 0.0


def test_after_a_gap_without_estimates_nothing_is_carried():
    f = BlendedFuser(SetDependentFuser(), blend_s=1.0)
    for k in range(10):
        f.estimate(100.0 + k * TS, BOTH)
    assert f.estimate(100.0 + 9 * TS + 1.5, V2).x[0] == 700.0 - STEP  # 1.5 s later: no blend
    assert f.switches == 0


XBOX = ("xbox360",)


@pytest.mark.parametrize("blend_s", [0.0, 1.0])
def test_on_the_adaptive_fusion_a_hand_over_between_cameras_no_longer_steps(track, blend_s):
    """Central's default method, two noise-free cameras 2 mm apart (their slow errors), as in
    the fault suite's storm: the v2 is out of the fusion (a restarted tracker waiting to
    rejoin), the xbox carries the loop alone, then the xbox is killed and the v2 takes over.
    Unblended the depth steps by about 0.9 mm in one tick (the storm's largest jumps); blended
    it does not step, and later it is the method's estimate again."""
    plain = make_fuser("adaptive", sigma_a2=2000.0)
    f = make_fuser("adaptive", sigma_a2=2000.0, blend_s=blend_s)
    assert isinstance(f, BlendedFuser) == (blend_s > 0)
    depths, raw = [], []
    for k in range(450):
        t = 100.0 + k / 30
        for sensor, bias in (("xbox360", 1.0), ("kinect_v2", -1.0)):
            if sensor == "xbox360" and t >= 110.0:
                continue  # killed
            x = (700.0 + bias, 0.0)
            fr = track(sensor, t, x, ((6.4, 0.5), (0.5, 38.1)), z=x[0], R=20.0, seq=k)
            f.add(fr)
            plain.add(fr)
        trusted = BOTH if t < 102.0 else (XBOX if t < 110.0 else V2)
        depths.append(f.estimate(t + 0.005, trusted).x[0])
        raw.append(plain.estimate(t + 0.005, trusted).x[0])
    jumps = np.abs(np.diff(depths))[60:]  # after the filter's start
    step = abs(np.diff(raw))[299]  # the hand-over tick (110 s)
    assert step > 0.8, step
    if blend_s == 0:
        assert jumps.max() == pytest.approx(step)
    else:
        # at the hand-over no step; after it the offset's decay (step / 30 per tick) plus the
        # method's own convergence on the one camera left, which passes through
        assert abs(depths[300] - depths[299]) < 0.05 * step
        assert jumps.max() < 0.2 < 0.25 * step, jumps.max()
        assert depths[-1] == raw[-1]  # 5 s later: the method's estimate, no offset left
        assert f.blended == 2 and f.unblended == 0  # 2 → 1 (both → xbox) and xbox → v2


def test_the_config_keys_are_checked():
    assert config_from_dict({}).central.fusion_blend_s == 1.0
    for key, bad in (
        ("fusion_blend_s", -0.1),
        ("fusion_blend_s", math.inf),
        ("fusion_blend_s", 11.0),
        ("fusion_blend_max_mm", 0.0),
        ("fusion_blend_max_mm", math.nan),
    ):
        with pytest.raises(ConfigError, match=f"central.{key}"):
            config_from_dict({"central": {key: bad}})
    with pytest.raises(ConfigError, match="blend_s"):
        make_fuser("naive", sigma_a2=1.0, blend_s=-1.0)
    with pytest.raises(ConfigError, match="blend_s"):
        BlendedFuser(AdaptiveFuser(sigma_a2=1.0), blend_s=0.0)
