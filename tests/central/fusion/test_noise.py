"""Camera noise from the tracker innovations: covariance matching, restarts, gated frames."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc import motion
from fusion_svc.central.fusion.noise import NoiseEstimator, accepted_measurement, cwna_noise


def _tracker_frames(
    track, *, sensor="kinect_v2", R_true=11.5, R_decl=60.0, n=900, seed=4, t0=100.0
):
    """A static head measured with noise R_true by the trackers' filter declaring R_decl."""
    rng = np.random.default_rng(seed)
    frames, x, P = [], None, None
    for k in range(n):
        t = t0 + k / 30
        z = 700.0 + np.sqrt(R_true) * rng.standard_normal()
        if x is None:
            x, P, K = np.array([z, 0.0]), np.diag([R_decl, 1000.0]), None
        else:
            x, P = motion.predict(x, P, 1 / 30, 2000.0)
            K = P[:, 0] / (P[0, 0] + R_decl)
            x, P = x + K * (z - x[0]), P - np.outer(K, P[0])
        frames.append(
            track(
                sensor,
                t,
                tuple(x),
                tuple(map(tuple, P)),
                z=z,
                R=R_decl,
                K=None if K is None else tuple(K),
                seq=k,
            )
        )
    return frames


def test_cwna_noise_by_hand():
    np.testing.assert_allclose(cwna_noise(0.5, 2.0), [[2 * 0.125 / 3, 0.25], [0.25, 1.0]])
    # the same interval cut in two gives the same noise (after propagation)
    F = motion.transition(0.25)
    two = F @ cwna_noise(0.25, 2.0) @ F.T + cwna_noise(0.25, 2.0)
    np.testing.assert_allclose(two, cwna_noise(0.5, 2.0))


@pytest.mark.parametrize("R_true", [11.5, 22.7, 60.0], ids=["v2", "xbox", "declared"])
def test_estimate_finds_the_real_noise_not_the_declared(track, R_true):
    est = NoiseEstimator(q=0.05, window_s=1e6, prior_samples=30.0)
    frames = _tracker_frames(track, R_true=R_true)
    for f in frames[:31]:
        est.add(f)
    assert est.R("kinect_v2") == 60.0  # the start-up is skipped: the declared R (the prior)
    for f in frames[31:]:
        est.add(f)
    assert est.samples("kinect_v2") == len(frames) - 1 - est.settle  # start-up skipped
    # 30 prior innovations at 60 mm² among ~870: R̂ ≈ (870 R + 30·60) / 900
    assert est.R("kinect_v2") == pytest.approx((868 * R_true + 30 * 60) / 898, rel=0.12)


def test_restart_keeps_the_estimate_and_gated_frames_are_not_samples(track):
    est = NoiseEstimator(q=0.05, window_s=1e6)
    for f in _tracker_frames(track, R_true=22.7, n=600):
        est.add(f)
    before, n = est.R("kinect_v2"), est.samples("kinect_v2")
    # a restarted tracker (seq from 0): the chain restarts, R̂ is kept
    restart = _tracker_frames(track, R_true=22.7, n=2, t0=200.0, seed=9)
    est.add(restart[0])
    assert est.samples("kinect_v2") == n and est.R("kinect_v2") == before
    # a frame whose z the tracker gated out (K None mid-chain) is not an innovation
    gated = track("kinect_v2", 200.1, restart[0].x, restart[0].P, z=900.0, K=None, seq=1)
    assert accepted_measurement(gated) is None
    est.add(gated)
    assert est.samples("kinect_v2") == n and est.R("kinect_v2") == before


def test_zero_innovations_stop_at_the_floor(track):
    est = NoiseEstimator(q=0.05, prior_samples=1.0, window_s=0.5, settle=0)
    for k in range(20):  # z equal to the predicted track: ν ≡ 0
        est.add(track("xbox360", 10.0 + k / 30, (700.0, 0.0), z=700.0, R=70.0, seq=k))
    assert est.R("xbox360") == pytest.approx(7.0)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="window_s"):
        NoiseEstimator(q=0.05, window_s=0.0)
