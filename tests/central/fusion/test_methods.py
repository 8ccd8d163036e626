"""Bar-Shalom–Campo, covariance intersection and centralized fusion, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc import motion
from fusion_svc.central.fusion.bar_shalom_campo import BarShalomCampoFuser, bsc_fuse
from fusion_svc.central.fusion.centralized import CentralizedFuser, kf_update
from fusion_svc.central.fusion.ci import CovarianceIntersectionFuser, ci_fuse, ci_omega
from fusion_svc.central.fusion.naive import NaiveFuser

Q = 2000.0
BOTH = ("xbox360", "kinect_v2")


def test_bsc_by_hand():
    P = 4.0 * np.eye(2)
    x, PF = bsc_fuse(np.array([700.0, 0.0]), P, np.array([704.0, 2.0]), P, 2.0 * np.eye(2))
    # S = 4+4−2−2 = 4, W = (4−2)/4 = 1/2: x = midpoint, P = 4 − 2·2/4 = 3 (naive: 2)
    np.testing.assert_allclose(x, [702.0, 1.0])
    np.testing.assert_allclose(PF, 3.0 * np.eye(2))


def test_bsc_without_cross_covariance_is_naive(track):
    a = track("xbox360", 10.0, (700.0, 1.0), ((7.0, 11.0), (11.0, 40.0)))
    b = track("kinect_v2", 10.0, (703.0, -1.0), ((6.0, 10.0), (10.0, 38.0)))
    x, P = bsc_fuse(np.array(a.x), np.array(a.P), np.array(b.x), np.array(b.P), np.zeros((2, 2)))
    naive = NaiveFuser(sigma_a2=Q)
    naive.add(a)
    naive.add(b)
    est = naive.estimate(10.0, BOTH)
    np.testing.assert_allclose(x, est.x)
    np.testing.assert_allclose(P, est.P)


def test_bsc_identical_tracks_give_the_track():
    P = np.diag([4.0, 9.0])
    x, PF = bsc_fuse(np.array([700.0, 0.0]), P, np.array([700.0, 0.0]), P, P)
    np.testing.assert_allclose(PF, P)


def test_bsc_fuser_uses_the_carried_cross_covariance(track):
    f = BarShalomCampoFuser(sigma_a2=Q)
    P = ((7.0, 11.0), (11.0, 40.0))
    f.add(track("xbox360", 10.0, (700.0, 0.0), P, seq=0))
    f.add(track("kinect_v2", 10.0, (702.0, 0.0), P, seq=0))
    f.add(track("xbox360", 10.033, (700.0, 0.0), P, K=(0.1, 0.17), seq=1))
    f.add(track("kinect_v2", 10.036, (702.0, 0.0), P, K=(0.1, 0.18), seq=1))
    t = 10.05
    (_, x1, P1), (_, x2, P2) = f.tracks(t, BOTH)
    P12 = f.cross.at(t)
    assert P12[0, 0] > 0
    est = f.estimate(t, BOTH)
    x, PF = bsc_fuse(x1, P1, x2, P2, P12)
    np.testing.assert_allclose(est.x, x)
    naive = NaiveFuser(sigma_a2=Q)
    for fr in f.tracks(t, BOTH):
        naive.add(fr[0])
    assert est.P[0, 0] > naive.estimate(t, BOTH).P[0, 0]  # honest: larger than naive


def test_rejoin_after_a_restart_is_smooth(track):
    f = BarShalomCampoFuser(sigma_a2=Q)
    steady = ((7.0, 11.0), (11.0, 40.0))
    for k in range(5):
        f.add(track("xbox360", 10.0 + 0.033 * k, (700.0, 0.0), steady, seq=k))
    before = f.estimate(10.15, BOTH).x[0]
    # kinect_v2 (re)joins with a fresh filter, 8 mm away: large P, small weight
    f.add(track("kinect_v2", 10.14, (708.0, 0.0), ((60.0, 0.0), (0.0, 1000.0)), seq=0))
    after = f.estimate(10.15, BOTH).x[0]
    assert 0 < after - before < 0.15 * 8.0


def test_ci_omega_and_fusion_by_hand():
    P1, P2 = np.diag([1.0, 4.0]), np.diag([4.0, 1.0])
    assert ci_omega(P1, P2) == pytest.approx(0.5)
    assert ci_omega(P1, P2, criterion="trace") == pytest.approx(0.5, abs=1e-4)
    x, P, w = ci_fuse(np.zeros(2), P1, np.array([4.0, 4.0]), P2)
    # ω = ½: P⁻¹ = ½ diag(1, ¼) + ½ diag(¼, 1) = diag(5/8, 5/8)
    np.testing.assert_allclose(P, 1.6 * np.eye(2))
    np.testing.assert_allclose(x, [0.8, 3.2])
    # a track that is better in every direction takes it all
    assert ci_omega(np.eye(2), 4 * np.eye(2)) == 1.0
    with pytest.raises(ValueError, match="criterion"):
        ci_omega(P1, P2, criterion="max")


def test_ci_is_consistent_for_any_correlation():
    P1, P2 = np.diag([2.0, 5.0]), np.array([[3.0, 0.5], [0.5, 2.0]])
    _, P, _ = ci_fuse(np.zeros(2), P1, np.zeros(2), P2)
    for rho in np.linspace(-0.9, 0.9, 7):  # true cross-covariance: any within the bounds
        L1, L2 = np.linalg.cholesky(P1), np.linalg.cholesky(P2)
        P12 = rho * L1 @ L2.T
        _, P_true = bsc_fuse(np.zeros(2), P1, np.zeros(2), P2, P12)
        w = ci_omega(P1, P2)
        Pinv = np.linalg.inv(P)
        K1, K2 = w * P @ np.linalg.inv(P1), (1 - w) * P @ np.linalg.inv(P2)
        actual = K1 @ P1 @ K1.T + K2 @ P2 @ K2.T + K1 @ P12 @ K2.T + K2 @ P12.T @ K1.T
        assert np.all(np.linalg.eigvalsh(P - actual) > -1e-9), rho
        assert np.all(np.linalg.eigvalsh(Pinv) > 0) and P_true is not None


def test_ci_fuser(track):
    f = CovarianceIntersectionFuser(sigma_a2=Q)
    f.add(track("xbox360", 10.0, (0.0 + 700, 0.0), ((1.0, 0.0), (0.0, 4.0))))
    f.add(track("kinect_v2", 10.0, (704.0, 4.0), ((4.0, 0.0), (0.0, 1.0))))
    np.testing.assert_allclose(f.estimate(10.0, BOTH).P, 1.6 * np.eye(2))


def test_centralized_kf_by_hand(track):
    f = CentralizedFuser(sigma_a2=Q)
    f.add(track("kinect_v2", 10.0, (700.0, 0.0), ((4.0, 0.0), (0.0, 1.0)), z=700.0))
    f.add(track("xbox360", 10.1, (650.0, 0.0), ((99.0, 0.0), (0.0, 99.0)), z=702.0, R=70.0))
    est = f.estimate(10.1, BOTH)
    # start from the first track; predict 0.1 s: P = [[4.06, 1.1], [1.1, 21]]; update z = 702
    Pp = np.array([[4.06, 1.1], [1.1, 21.0]])
    K = Pp[:, 0] / (4.06 + 70.0)
    np.testing.assert_allclose(est.x, np.array([700.0, 0.0]) + K * 2.0)
    np.testing.assert_allclose(est.P, Pp - np.outer(K, Pp[0]), rtol=1e-9)  # the track's x, P unused


def test_centralized_applies_a_late_frame_at_its_capture_time(track):
    a = track("kinect_v2", 10.0, (700.0, 0.0), ((4.0, 0.0), (0.0, 1.0)), z=700.0, seq=0)
    b = track("xbox360", 10.05, z=701.0, R=70.0)
    c = track("kinect_v2", 10.033, z=699.0, seq=1)
    d = track("xbox360", 10.08, z=703.0, R=70.0, seq=1)
    f1, f2 = CentralizedFuser(sigma_a2=Q), CentralizedFuser(sigma_a2=Q)
    for fr in (a, c, b, d):
        f1.add(fr)
    for fr in (a, b, d, c):  # c arrives last, behind the other camera's frames
        f2.add(fr)
    e1, e2 = f1.estimate(10.1, BOTH), f2.estimate(10.1, BOTH)
    np.testing.assert_allclose(e2.x, e1.x)
    np.testing.assert_allclose(e2.P, e1.P)
    only_v2 = f1.estimate(10.1, ["kinect_v2"])  # the gate dropped the Xbox: its z are not used
    x, P = np.array([700.0, 0.0]), np.diag([4.0, 1.0])
    x, P = kf_update(*motion.predict(x, P, 0.033, Q), 699.0, 60.0)
    x, P = motion.predict(x, P, 0.1 - 0.033, Q)
    np.testing.assert_allclose(only_v2.x, x)
