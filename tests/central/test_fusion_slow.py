"""``adaptive`` with the cameras' slow errors as states: against the plain IMM and by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_svc.central.fusion import make_fuser
from fusion_svc.central.fusion_imm import AdaptiveFuser, ImmParams
from fusion_svc.central.fusion_slow import SlowErrorFuser
from fusion_svc.central.noise import cwna_noise
from fusion_svc.wire import TrackFrame

Q = 2000.0


def _frame(sensor: str, seq: int, t: float, z: float) -> TrackFrame:
    return TrackFrame(src=f"tracker.{sensor}", seq=seq, t_send=t + 0.01, sensor=sensor,
                      t_capture=t, x=(z, 0.0), P=((60.0, 0.0), (0.0, 100.0)), z=z, R=60.0,
                      K=None if seq == 0 else (0.3, 1.0), state="tracking", face=None,
                      fps=30.0, detector="cpu")


def _events(n: int = 120, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [(k / 30 + 0.01 * s, ("xbox360", "kinect_v2")[s], 700.0 + 3 * rng.standard_normal(),
             10.0 + 5 * s) for k in range(1, n) for s in (0, 1)]


def test_a_vanishing_slow_error_is_the_plain_imm():
    base = dict(q_quiet=0.1, q_move=10.0, tau_quiet=10.0, tau_move=1.0)
    slow = SlowErrorFuser(sigma_a2=Q, params=ImmParams(
        **base, slow=(("xbox360", 1e-9, 2.0), ("kinect_v2", 1e-9, 30.0))))
    plain = AdaptiveFuser(sigma_a2=Q, params=ImmParams(**base))
    f0 = _frame("xbox360", 0, 0.0, 700.0)
    s1, s2 = slow._initial(f0), plain._initial(f0)
    for te, sensor, z, R in _events():
        s1, s2 = slow._step(s1, te, sensor, z, R), plain._step(s2, te, sensor, z, R)
    assert s1.mu == pytest.approx(s2.mu, rel=1e-6)
    for t in (4.0, 4.5):
        (x1, P1), (x2, P2) = slow._output(s1, t), plain._output(s2, t)
        np.testing.assert_allclose(x1, x2, rtol=1e-9)
        np.testing.assert_allclose(P1, P2, rtol=1e-6)


def test_equal_modes_are_one_augmented_kalman_filter():
    """Both modes alike: the IMM is one KF on [d, ḋ, b_x, b_v], written out here."""
    var, tau = {"xbox360": 5.0, "kinect_v2": 2.0}, {"xbox360": 1.5, "kinect_v2": 30.0}
    p = ImmParams(q_quiet=1.0, q_move=1.0 + 1e-12, tau_quiet=10.0, tau_move=1.0,
                  slow=tuple((s, var[s], tau[s]) for s in ("xbox360", "kinect_v2")))
    fz = SlowErrorFuser(sigma_a2=Q, params=p)
    st = fz._initial(_frame("xbox360", 0, 0.0, 700.0))
    x = np.array([700.0, 0.0, 0.0, 0.0])
    P = np.diag([60.0, 100.0, 5.0, 2.0])
    t = 0.0
    for te, sensor, z, R in _events(40, seed=1):
        dt = te - t
        F, Qd = np.eye(4), np.zeros((4, 4))
        F[0, 1] = dt
        Qd[:2, :2] = cwna_noise(dt, 1.0)
        for i, s in ((2, "xbox360"), (3, "kinect_v2")):
            phi = math.exp(-dt / tau[s])
            F[i, i], Qd[i, i] = phi, var[s] * (1 - phi ** 2)
        x, P = F @ x, F @ P @ F.T + Qd
        H = np.array([1.0, 0.0, float(sensor == "xbox360"), float(sensor == "kinect_v2")])
        Rw = max(R - var[sensor], 0.25 * R)
        K = P @ H / (H @ P @ H + Rw)
        x, P = x + K * (z - H @ x), (np.eye(4) - np.outer(K, H)) @ P
        t = te
        st = fz._step(st, te, sensor, z, R)
    xo, Po = fz._output(st, t)
    np.testing.assert_allclose(xo, x[:2], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Po, P[:2, :2], rtol=1e-6)


def test_a_slow_error_cannot_be_averaged_away():
    """One camera for 10 s: the white-noise filter's depth variance falls far below the slow
    error's; the slow-error filter's stays near it."""
    out = {}
    for name, slow in (("white", ()), ("slow", (("kinect_v2", 2.0, 30.0),))):
        fz = make_fuser("adaptive", sigma_a2=Q, params=ImmParams(slow=slow))
        for k in range(300):
            fz.add(_frame("kinect_v2", k, k / 30, 700.0 + (-1) ** k))
        out[name] = fz.estimate(10.0, ("kinect_v2",)).P[0, 0]
    assert isinstance(make_fuser("adaptive", sigma_a2=Q, params=ImmParams(
        slow=(("kinect_v2", 2.0, 30.0),))), SlowErrorFuser)
    assert out["white"] < 0.5 and 1.5 < out["slow"] < 2.5


@pytest.mark.parametrize("slow,match", [
    ((("xbox360", 0.0, 1.0),), "expected \\(sensor, var"),
    ((("xbox360", 1.0, math.nan),), "expected \\(sensor, var"),
    ((("xbox360", 1.0),), "expected \\(sensor, var"),
    ((("xbox360", 1.0, 1.0), ("xbox360", 2.0, 1.0)), "listed twice"),
], ids=["zero-var", "nan-tau", "short", "twice"])
def test_bad_slow_settings_are_refused(slow, match):
    with pytest.raises(ValueError, match=match):
        ImmParams(slow=slow)


def test_slow_fuser_needs_a_camera():
    with pytest.raises(ValueError, match="params.slow"):
        SlowErrorFuser(sigma_a2=Q, params=ImmParams())
