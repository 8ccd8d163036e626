"""Tests of the local Kalman filter (fusion_svc/local_tracker/kf.py)."""

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.local_tracker.kf import P0_DIAG, LocalKF, TrackState


def test_one_predict_and_update_against_hand_computation():
    kf = LocalKF(sigma_a2=2000.0, R_mm2=70.0)
    s0 = kf.init(700.0, 10.0)
    assert s0.x == (700.0, 0.0) and s0.P == ((100.0, 0.0), (0.0, 1e4))
    dt, q = 1.0 / 30.0, 2000.0
    # predict: P' = F P Fᵀ + Q
    p00 = 100.0 + dt * dt * 1e4 + q * dt**4 / 4
    p01 = dt * 1e4 + q * dt**3 / 2
    p11 = 1e4 + q * dt**2
    p = kf.predict(s0, 10.0 + dt)
    assert p.t == pytest.approx(10.0 + dt)
    assert p.x == pytest.approx((700.0, 0.0))
    assert p.P[0] == pytest.approx((p00, p01)) and p.P[1] == pytest.approx((p01, p11))
    assert p.K is None
    # update with z = 705: S = P'00 + R, K = P'[:, 0] / S, P = P' − K Kᵀ S
    S = p00 + 70.0
    k0, k1 = p00 / S, p01 / S
    u = kf.update(p, 705.0)
    assert u.K == pytest.approx((k0, k1))
    assert u.y == pytest.approx(5.0) and u.S == pytest.approx(S)
    assert u.x == pytest.approx((700.0 + 5.0 * k0, 5.0 * k1))
    assert u.P[0] == pytest.approx((p00 - k0 * k0 * S, p01 - k0 * k1 * S))
    assert u.P[1] == pytest.approx((p01 - k1 * k0 * S, p11 - k1 * k1 * S))
    assert u.nis == pytest.approx(25.0 / S)


def test_from_config_uses_sigma_a2_and_sensor_R():
    cfg = Config().tracker
    kf = LocalKF.from_config(cfg, cfg.sensors["xbox360"])
    assert (kf.sigma_a2, kf.R) == (2000.0, 70.0)
    assert LocalKF.from_config(cfg, cfg.sensors["kinect_v2"]).R == 60.0
    assert kf.P0 == P0_DIAG and kf.gate_nis == 25.0


def test_predict_grows_and_update_shrinks_the_covariance():
    kf = LocalKF(sigma_a2=2000.0, R_mm2=60.0)
    s = kf.init(700.0, 0.0)
    assert s.x == (700.0, 0.0)
    s2 = kf.predict(s, 0.1)
    assert s2.K is None and s2.t == 0.1 and s2.P[0][0] > s.P[0][0]
    s3 = kf.update(s2, 710.0)
    assert s3.K is not None and 700.0 < s3.x[0] < 710.0 and s3.P[0][0] < s2.P[0][0]


def test_state_is_frozen_and_time_cannot_go_back():
    kf = LocalKF(sigma_a2=2000.0, R_mm2=60.0)
    s = kf.init(700.0, 5.0)
    with pytest.raises(AttributeError):
        s.x = (1.0, 2.0)  # type: ignore[misc]
    with pytest.raises(ValueError, match="t: expected >= the state's time"):
        kf.predict(s, 4.0)


def test_gate_rejects_outliers_and_keeps_the_prediction():
    kf = LocalKF(sigma_a2=2000.0, R_mm2=60.0, gate_nis=9.0)
    s = kf.predict(kf.init(700.0, 0.0), 1 / 30)
    far = kf.update(s, 760.0)  # y² / S ≈ 3600 / 160 ≫ 9
    assert far.rejected and far.K is None and far.x == s.x and far.P == s.P
    assert far.nis > 9.0
    near = kf.update(s, 705.0)
    assert not near.rejected and near.K is not None


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sigma_a2": 0.0, "R_mm2": 60.0}, "sigma_a2"),
        ({"sigma_a2": 2000.0, "R_mm2": float("nan")}, "R_mm2"),
        ({"sigma_a2": 2000.0, "R_mm2": 60.0, "gate_nis": -1.0}, "gate_nis"),
    ],
    ids=["sigma", "R", "gate"],
)
def test_bad_parameters_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LocalKF(**kwargs)


def test_trackstate_arrays():
    s = TrackState((1.0, 2.0), ((3.0, 0.5), (0.5, 4.0)), 0.0)
    assert s.x_array().tolist() == [1.0, 2.0] and s.P_array()[1, 1] == 4.0 and s.nis is None


def test_arithmetic_is_filterpys_bit_for_bit():
    """The numpy steps repeat filterpy's KalmanFilter operation for operation (the tracker no
    longer imports filterpy: it pulls in scipy.stats, most of a restart)."""
    from filterpy.kalman import KalmanFilter

    from fusion_svc import motion

    kf = LocalKF(sigma_a2=2000.0, R_mm2=70.0)
    ref = KalmanFilter(dim_x=2, dim_z=1)
    ref.H, ref.R = motion.H.copy(), np.array([[70.0]])
    rng = np.random.default_rng(3)
    s = kf.init(700.0, 0.0)
    for k in range(1, 40):
        t = k / 30.0 + rng.uniform(0, 0.005)
        ref.x, ref.P = np.array([[s.x[0]], [s.x[1]]]), s.P_array()
        ref.predict(F=motion.transition(t - s.t), Q=motion.process_noise(t - s.t, 2000.0))
        s = kf.predict(s, t)
        assert s.x == (ref.x[0, 0], ref.x[1, 0]) and s.P[0][0] == ref.P[0, 0]
        z = 700.0 + rng.normal(0, 8.0)
        ref.update(np.array([[z]]))
        s = kf.update(s, z)
        assert s.x == (ref.x[0, 0], ref.x[1, 0])
        assert (s.P[0][0], s.P[1][1]) == (ref.P[0, 0], ref.P[1, 1])
        assert s.K == (ref.K[0, 0], ref.K[1, 0]) and s.S == ref.S.item()
