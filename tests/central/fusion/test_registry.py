"""Fusion: the naive information-sum rule, prediction to the control instant, late frames."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.central.fusion import METHODS, FusedEstimate, make_fuser
from fusion_svc.central.fusion.naive import NaiveFuser
from fusion_svc.errors import ConfigError

Q = 2000.0


def test_naive_fuses_two_tracks_by_hand(track):
    f = make_fuser("naive", sigma_a2=Q)
    f.add(track("xbox360", 10.0, (700.0, 0.0), ((4.0, 0.0), (0.0, 1.0))))
    f.add(track("kinect_v2", 10.0, (704.0, 2.0), ((4.0, 0.0), (0.0, 3.0))))
    est = f.estimate(10.0, ("xbox360", "kinect_v2"))
    # P_F = (P1⁻¹ + P2⁻¹)⁻¹ = diag(1/(1/4+1/4), 1/(1+1/3)) = diag(2, 0.75)
    np.testing.assert_allclose(est.P, [[2.0, 0.0], [0.0, 0.75]])
    # x_F = P_F (P1⁻¹x1 + P2⁻¹x2) = [2·(175+176), 0.75·(0 + 2/3)] = [702, 0.5]
    np.testing.assert_allclose(est.x, [702.0, 0.5])
    assert est.sensors == ("kinect_v2", "xbox360")
    assert isinstance(est, FusedEstimate) and est.t == 10.0


def test_each_track_is_predicted_to_the_control_instant(track):
    f = NaiveFuser(sigma_a2=Q)
    f.add(track("kinect_v2", 10.0, (700.0, 10.0), ((4.0, 0.0), (0.0, 1.0))))
    est = f.estimate(10.1, ["kinect_v2"])
    # x = F x = [700 + 0.1·10, 10]; P = F P Fᵀ + Q(0.1), Q = 2000·[[2.5e-5, 5e-4], [5e-4, 1e-2]]
    np.testing.assert_allclose(est.x, [701.0, 10.0])
    np.testing.assert_allclose(est.P, [[4.01 + 0.05, 0.1 + 1.0], [0.1 + 1.0, 1.0 + 20.0]])
    assert est.t_capture_oldest == 10.0


def test_tracks_of_different_ages_meet_at_t(track):
    f = NaiveFuser(sigma_a2=Q)
    f.add(track("xbox360", 9.95, (700.0, 20.0)))
    f.add(track("kinect_v2", 9.99, (701.0, 20.0)))
    est = f.estimate(10.0, ["xbox360", "kinect_v2"])
    assert est.t_capture_oldest == 9.95
    # both move by their own rate over their own age: 700 + 1.0 and 701 + 0.2
    assert 701.0 < est.x[0] < 701.2
    lone = f.estimate(10.0, ["kinect_v2"])
    np.testing.assert_allclose(lone.x, [701.2, 20.0])


def test_late_and_out_of_order_frames_are_ignored_and_counted(track):
    f = NaiveFuser(sigma_a2=Q)
    f.add(track("xbox360", 10.0, (700.0, 0.0)))
    f.add(track("xbox360", 9.9, (650.0, 0.0)))  # captured earlier, arrived later
    f.add(track("xbox360", 10.0, (660.0, 0.0)))  # same capture again
    est = f.estimate(10.0, ["xbox360"])
    assert est.x[0] == pytest.approx(700.0)
    assert f.late == {"xbox360": 2}
    f.add(track("xbox360", 10.1, (701.0, 0.0)))
    assert f.estimate(10.1, ["xbox360"]).x[0] == pytest.approx(701.0)


def test_only_the_given_sensors_are_fused(track):
    f = NaiveFuser(sigma_a2=Q)
    assert f.estimate(10.0, ["xbox360", "kinect_v2"]) is None
    f.add(track("xbox360", 10.0, (700.0, 0.0)))
    f.add(track("kinect_v2", 10.0, (710.0, 0.0)))
    assert f.estimate(10.0, []) is None
    assert f.estimate(10.0, ["kinect_v2"]).x[0] == pytest.approx(710.0)


def test_make_fuser_names_an_unknown_method():
    with pytest.raises(ConfigError, match="'kalman-magic'"):
        make_fuser("kalman-magic", sigma_a2=Q)
    with pytest.raises(ConfigError, match="sigma_a2"):
        make_fuser("naive", sigma_a2=0.0)


@pytest.mark.parametrize("method", list(METHODS), ids=list(METHODS))
def test_every_method_fuses_one_track_to_itself(track, method):
    f = make_fuser(method, sigma_a2=Q)
    f.add(track("kinect_v2", 10.0, (700.0, 0.0), ((6.4, 10.9), (10.9, 38.1)), z=700.0))
    est = f.estimate(10.0, ["kinect_v2"])
    assert est is not None and est.sensors == ("kinect_v2",)
    assert est.x[0] == pytest.approx(700.0, abs=1e-6)
    assert np.all(np.linalg.eigvalsh(est.P) > 0)
