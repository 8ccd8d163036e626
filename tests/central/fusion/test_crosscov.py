"""Cross-covariance recursion: against a Monte-Carlo estimate, time order, restarts."""

from __future__ import annotations

import numpy as np

from fusion_svc import motion
from fusion_svc.central.fusion.crosscov import CrossCovariance
from fusion_svc.wire import TrackFrame

Q = 2000.0
R = {"kinect_v2": 60.0, "xbox360": 70.0}


def _schedule(seed: int, duration: float = 3.0) -> list[tuple[float, str]]:
    """Jittered 30 Hz capture times of both cameras, merged in time order."""
    rng = np.random.default_rng(seed)
    ev = []
    for s, t in (("kinect_v2", 0.0), ("xbox360", 0.011)):
        while t < duration:
            ev.append((t, s))
            t += 1 / 30 + 0.003 * rng.standard_normal()
    return sorted(ev)


def _monte_carlo(events, n_runs: int, t_end: float, seed: int):
    """Both local KFs on n_runs independent truths; returns the errors at t_end, the frames
    of one run (gains and covariances are the same in every run) and the filters' P."""
    rng = np.random.default_rng(seed)
    X = np.zeros((n_runs, 2))
    X[:, 0] = 700.0
    est = {s: None for s in R}
    Pf = {s: None for s in R}
    t_last = {s: 0.0 for s in R}
    seq = {s: 0 for s in R}
    frames = []
    t = 0.0
    for te, s in events:
        dt = te - t  # truth: white-noise acceleration over each merged sub-interval
        L = np.linalg.cholesky(motion.process_noise(dt, Q) + 1e-12 * np.eye(2))
        X = X @ motion.transition(dt).T + rng.standard_normal((n_runs, 2)) @ L.T
        t = te
        z = X[:, 0] + np.sqrt(R[s]) * rng.standard_normal(n_runs)
        if est[s] is None:
            est[s] = np.c_[z, np.zeros(n_runs)]
            Pf[s] = np.diag([R[s], 1000.0])
            K = None
        else:
            F = motion.transition(te - t_last[s])
            xp = est[s] @ F.T
            P = F @ Pf[s] @ F.T + motion.process_noise(te - t_last[s], Q)
            K = P[:, 0] / (P[0, 0] + R[s])
            est[s] = xp + np.outer(z - xp[:, 0], K)
            Pf[s] = P - np.outer(K, P[0, :])
        t_last[s] = te
        frames.append(
            TrackFrame(
                src=f"tracker.{s}",
                seq=seq[s],
                t_send=te,
                sensor=s,
                t_capture=te,
                x=(700.0, 0.0),
                P=((1.0, 0.0), (0.0, 1.0)),
                z=700.0,
                R=R[s],
                K=None if K is None else tuple(K),
                state="tracking",
                face=None,
                fps=30.0,
                detector="cpu",
            )
        )
        seq[s] += 1
    dt = t_end - t
    L = np.linalg.cholesky(motion.process_noise(dt, Q) + 1e-12 * np.eye(2))
    X = X @ motion.transition(dt).T + rng.standard_normal((n_runs, 2)) @ L.T
    err = {s: est[s] @ motion.transition(t_end - t_last[s]).T - X for s in R}
    P_end = {s: motion.predict(np.zeros(2), Pf[s], t_end - t_last[s], Q)[1] for s in R}
    return err, frames, P_end


def test_recursion_matches_monte_carlo():
    events = _schedule(3)
    t_end = events[-1][0] + 0.02
    n = 4000
    err, frames, P_end = _monte_carlo(events, n, t_end, seed=4)
    cc = CrossCovariance("kinect_v2", "xbox360", sigma_a2=Q)
    for f in frames:
        cc.add(f)
    P12 = cc.at(t_end)
    mc = err["kinect_v2"].T @ err["xbox360"] / n
    sd = np.sqrt(np.outer(np.diag(P_end["kinect_v2"]), np.diag(P_end["xbox360"])) / n)
    assert np.all(np.abs(P12 - mc) < 4.5 * sd + 0.03 * np.abs(mc)), (P12, mc, sd)
    assert P12[0, 0] > 10 * sd[0, 0]  # clearly not zero: the independence assumption is wrong


def test_frames_out_of_time_order_across_sensors_give_the_same_result():
    events = _schedule(5, duration=1.5)
    _, frames, _ = _monte_carlo(events, 2, events[-1][0], seed=6)
    in_order = CrossCovariance("kinect_v2", "xbox360", sigma_a2=Q)
    for f in frames:
        in_order.add(f)
    shuffled = CrossCovariance("kinect_v2", "xbox360", sigma_a2=Q)
    # swap neighbours of different sensors: each camera's own frames stay in order
    order = list(frames)
    for i in range(0, len(order) - 1, 2):
        if order[i].sensor != order[i + 1].sensor:
            order[i], order[i + 1] = order[i + 1], order[i]
    assert order != frames
    for f in order:
        shuffled.add(f)
    t = frames[-1].t_capture + 0.01
    np.testing.assert_allclose(shuffled.at(t), in_order.at(t), rtol=1e-12, atol=1e-12)
    assert shuffled.skipped == 0


def test_starts_at_zero_and_restarts_with_a_tracker(track):
    cc = CrossCovariance("kinect_v2", "xbox360", sigma_a2=Q)
    cc.add(track("kinect_v2", 10.0, seq=0))
    assert not cc.at(10.1).any()  # one tracker only
    cc.add(track("xbox360", 10.01, seq=0))
    np.testing.assert_allclose(cc.at(10.01), 0.0)
    np.testing.assert_allclose(cc.at(10.11), motion.process_noise(0.1, Q))  # common noise
    cc.add(track("kinect_v2", 10.03, seq=1))
    cc.add(track("xbox360", 10.04, seq=1))
    assert cc.at(10.05)[0, 0] > 0
    cc.add(track("xbox360", 10.07, seq=0))  # the tracker restarted: seq went back
    assert cc.restarts == 1
    np.testing.assert_allclose(cc.at(10.07), 0.0)


def test_a_frame_behind_the_window_is_skipped(track):
    cc = CrossCovariance("kinect_v2", "xbox360", sigma_a2=Q, window_s=0.1)
    cc.add(track("kinect_v2", 10.0, seq=0))
    cc.add(track("xbox360", 10.0, seq=0))
    for k in range(1, 10):
        cc.add(track("kinect_v2", 10.0 + 0.033 * k, seq=k))
    cc.add(track("xbox360", 10.02, seq=1))
    assert cc.skipped == 1
