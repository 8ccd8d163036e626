"""``adaptive`` with the cameras' slow errors as states: against the plain IMM and by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_svc.central.fusion import make_fuser
from fusion_svc.central.fusion.adaptive import AdaptiveFuser, ImmParams
from fusion_svc.central.fusion.noise import cwna_noise
from fusion_svc.central.fusion.slow import SlowErrorFuser
from fusion_svc.wire import TrackFrame

Q = 2000.0


def _frame(sensor: str, seq: int, t: float, z: float) -> TrackFrame:
    return TrackFrame(
        src=f"tracker.{sensor}",
        seq=seq,
        t_send=t + 0.01,
        sensor=sensor,
        t_capture=t,
        x=(z, 0.0),
        P=((60.0, 0.0), (0.0, 100.0)),
        z=z,
        R=60.0,
        K=None if seq == 0 else (0.3, 1.0),
        state="tracking",
        face=None,
        fps=30.0,
        detector="cpu",
    )


def _events(n: int = 120, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [
        (
            k / 30 + 0.01 * s,
            ("xbox360", "kinect_v2")[s],
            700.0 + 3 * rng.standard_normal(),
            10.0 + 5 * s,
        )
        for k in range(1, n)
        for s in (0, 1)
    ]


def test_a_vanishing_slow_error_is_the_plain_imm():
    base = dict(q_quiet=0.1, q_move=10.0, tau_quiet=10.0, tau_move=1.0)
    slow = SlowErrorFuser(
        sigma_a2=Q,
        params=ImmParams(**base, slow=(("xbox360", 1e-9, 2.0), ("kinect_v2", 1e-9, 30.0))),
    )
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
    p = ImmParams(
        q_quiet=1.0,
        q_move=1.0 + 1e-12,
        tau_quiet=10.0,
        tau_move=1.0,
        slow=tuple((s, var[s], tau[s]) for s in ("xbox360", "kinect_v2")),
    )
    fz = SlowErrorFuser(sigma_a2=Q, params=p)
    st = fz._initial(_frame("xbox360", 0, 0.0, 700.0))
    x = np.array([700.0, 0.0, 0.0, 0.0])
    P = np.diag([60.0, 100.0, 5.0, 2.0])
    P[0, 2] = P[2, 0] = -5.0  # the first (Xbox) depth holds the Xbox's bias
    t = 0.0
    for te, sensor, z, R in _events(40, seed=1):
        dt = te - t
        F, Qd = np.eye(4), np.zeros((4, 4))
        F[0, 1] = dt
        Qd[:2, :2] = cwna_noise(dt, 1.0)
        for i, s in ((2, "xbox360"), (3, "kinect_v2")):
            phi = math.exp(-dt / tau[s])
            F[i, i], Qd[i, i] = phi, var[s] * (1 - phi**2)
        x, P = F @ x, F @ P @ F.T + Qd
        H = np.array([1.0, 0.0, float(sensor == "xbox360"), float(sensor == "kinect_v2")])
        K = P @ H / (H @ P @ H + R)  # R̂ taken for the white part
        x, P = x + K * (z - H @ x), (np.eye(4) - np.outer(K, H)) @ P
        t = te
        st = fz._step(st, te, sensor, z, R)
    xo, Po = fz._output(st, t)
    np.testing.assert_allclose(xo, x[:2], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Po, P[:2, :2], rtol=1e-6)


def _dense_imm(events, *, q, tau_mode, slow, x0, P0, t0=0.0):
    """An independent IMM on [d, ḋ, b…] written with matrices throughout (a check of the
    fuser's mixing, not a copy of its code)."""
    n = 2 + len(slow)
    idx = {s: 2 + i for i, (s, _, _) in enumerate(slow)}
    xs, Ps, mu, t = [x0.copy(), x0.copy()], [P0.copy(), P0.copy()], np.array([0.5, 0.5]), t0
    for te, sensor, z, R in events:
        dt = te - t
        a, b = 1 - math.exp(-dt / tau_mode[0]), 1 - math.exp(-dt / tau_mode[1])
        Pi = np.array([[1 - a, a], [b, 1 - b]])  # Pi[i, j]: from mode i to j
        c = mu @ Pi
        W = (Pi * mu[:, None]) / c[None, :]  # W[i, j] = μ_{i|j}
        mixed = []
        for j in range(2):
            xm = sum(W[i, j] * xs[i] for i in range(2))
            Pm = sum(W[i, j] * (Ps[i] + np.outer(xs[i] - xm, xs[i] - xm)) for i in range(2))
            mixed.append((xm, Pm))
        H = np.zeros(n)
        H[0] = 1.0
        if sensor in idx:
            H[idx[sensor]] = 1.0
        like = []
        for j in range(2):
            F, Qd = np.eye(n), np.zeros((n, n))
            F[0, 1] = dt
            Qd[:2, :2] = cwna_noise(dt, q[j])
            for s_, var, tau in slow:
                phi = math.exp(-dt / tau)
                F[idx[s_], idx[s_]], Qd[idx[s_], idx[s_]] = phi, var * (1 - phi**2)
            xp, Pp = F @ mixed[j][0], F @ mixed[j][1] @ F.T + Qd
            S = H @ Pp @ H + R
            nu = z - H @ xp
            K = Pp @ H / S
            xs[j], Ps[j] = xp + K * nu, (np.eye(n) - np.outer(K, H)) @ Pp
            like.append(math.exp(-0.5 * nu * nu / S) / math.sqrt(2 * math.pi * S))
        mu = c * np.array(like)
        mu = mu / mu.sum()
        t = te
    x = mu[0] * xs[0] + mu[1] * xs[1]
    P = sum(mu[j] * (Ps[j] + np.outer(xs[j] - x, xs[j] - x)) for j in range(2))
    return x, P, mu


def test_distinct_modes_and_biases_match_an_independent_imm():
    """A move (so the modes differ) seen by two cameras with slow errors of their own."""
    slow = (("xbox360", 6.0, 1.0), ("kinect_v2", 0.8, 2.3))
    p = ImmParams(q_quiet=0.1, q_move=30.0, tau_quiet=20.0, tau_move=1.0, slow=slow)
    fz = SlowErrorFuser(sigma_a2=Q, params=p)
    rng = np.random.default_rng(4)
    events = []
    for k in range(1, 90):
        for s, off, bias in ((0, 0.0, 3.0), (1, 0.013, -1.0)):
            te = k / 30 + off
            truth = 700.0 - (5.0 * (te - 1.0) if te > 1.0 else 0.0)  # moves at 5 mm/s from 1 s
            events.append(
                (
                    te,
                    ("xbox360", "kinect_v2")[s],
                    truth + bias + 2 * rng.standard_normal(),
                    (20.0, 9.0)[s],
                )
            )
    st = s0 = fz._initial(_frame("xbox360", 0, 0.0, 703.0))
    for e in events:
        st = fz._step(st, *e)
    x, P, mu = _dense_imm(
        events,
        q=(0.1, 30.0),
        tau_mode=(20.0, 1.0),
        slow=slow,
        x0=s0.models[0][0],
        P0=s0.models[0][1],
    )
    # the case is not trivial: the modes' states differ and the biases are far from 0
    assert np.abs(st.models[0][0] - st.models[1][0]).max() > 0.05 and abs(x[2]) > 0.1
    assert st.mu == pytest.approx(tuple(mu), rel=1e-6)
    xo, Po = fz._output(st, events[-1][0])
    np.testing.assert_allclose(xo, x[:2], rtol=1e-9)
    np.testing.assert_allclose(Po, P[:2, :2], rtol=1e-6)
    full = st.mu[0] * st.models[0][0] + st.mu[1] * st.models[1][0]
    np.testing.assert_allclose(full[2:], x[2:], rtol=1e-6, atol=1e-9)  # the bias states


def test_a_camera_without_a_slow_error_enters_as_white():
    p = ImmParams(slow=(("kinect_v2", 2.0, 30.0),))
    fz = make_fuser("adaptive", sigma_a2=Q, params=p)
    for k in range(60):
        fz.add(_frame("kinect_v2", k, k / 30, 700.0 + (-1) ** k))
        fz.add(_frame("xbox360", k, k / 30 + 0.01, 702.0 + (-1) ** k))
    est = fz.estimate(2.0, ("kinect_v2", "xbox360"))
    assert est is not None and np.all(np.isfinite(est.P)) and 700.0 < est.x[0] < 702.0


def test_a_slow_error_cannot_be_averaged_away():
    """One camera for 10 s: the white-noise filter's depth variance falls far below the slow
    error's; the slow-error filter's stays near it."""
    out = {}
    for name, slow in (("white", ()), ("slow", (("kinect_v2", 2.0, 30.0),))):
        fz = make_fuser("adaptive", sigma_a2=Q, params=ImmParams(slow=slow))
        for k in range(300):
            fz.add(_frame("kinect_v2", k, k / 30, 700.0 + (-1) ** k))
        out[name] = fz.estimate(10.0, ("kinect_v2",)).P[0, 0]
    assert isinstance(
        make_fuser("adaptive", sigma_a2=Q, params=ImmParams(slow=(("kinect_v2", 2.0, 30.0),))),
        SlowErrorFuser,
    )
    assert out["white"] < 0.5 and 1.5 < out["slow"] < 2.5


@pytest.mark.parametrize(
    "slow,match",
    [
        ((("xbox360", 0.0, 1.0),), "expected \\(sensor, var"),
        ((("xbox360", 1.0, math.nan),), "expected \\(sensor, var"),
        ((("xbox360", 1.0),), "expected \\(sensor, var"),
        ((("xbox360", 1.0, 1.0), ("xbox360", 2.0, 1.0)), "listed twice"),
    ],
    ids=["zero-var", "nan-tau", "short", "twice"],
)
def test_bad_slow_settings_are_refused(slow, match):
    with pytest.raises(ValueError, match=match):
        ImmParams(slow=slow)


def test_slow_fuser_needs_a_camera():
    with pytest.raises(ValueError, match="params.slow"):
        SlowErrorFuser(sigma_a2=Q, params=ImmParams())
