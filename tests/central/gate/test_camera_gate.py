"""The shifted camera and the camera gate (central/gate/camera_gate.py)."""

from __future__ import annotations

import pytest


def _said(flagged, suspect=None):
    from fusion_svc.central.gate.base import Disagreement

    return Disagreement(0.0, 10.0, flagged, 0.0, 0.0, suspect)


def test_a_shifted_camera_stays_out_until_the_cameras_agree():
    from fusion_svc.central.gate.camera_gate import ShiftedCamera

    both = ("xbox360", "kinect_v2")
    s = ShiftedCamera(clear_s=2.0)
    assert s.trusted(both) == both
    s.update(10.0, _said(True, "xbox360"))
    assert s.trusted(both) == ("kinect_v2",)
    s.update(10.5, None)  # kinect_v2 gone: the test cannot run
    assert s.trusted(("xbox360",)) == ()  # the shifted one alone is not trusted
    s.update(11.0, _said(False))  # both back, quiet...
    s.update(12.5, _said(True))  # ...then flagged again (unnamed): restart
    s.update(13.0, _said(False))
    s.update(14.9, _said(False))
    assert s.name == "xbox360"  # 1.9 s of agreement: not yet
    s.update(15.0, _said(False))
    assert s.name is None and s.trusted(both) == both
    with pytest.raises(ValueError, match="clear_s"):
        ShiftedCamera(clear_s=-1.0)


class _Counting:
    """A disagreement test that names ``kinect_v2`` on its first run, then is quiet."""

    def __init__(self):
        self.updates = self.resets = 0

    def update(self, t):
        from fusion_svc.central.gate.base import Disagreement

        self.updates += 1
        first = self.updates == 1
        return Disagreement(0.0, 10.0, first, 0.0, 0.0, "kinect_v2" if first else None)

    def reset(self):
        self.resets += 1


def test_camera_gate_runs_the_test_only_on_two_cameras():
    from fusion_svc.central.gate.camera_gate import CameraGate

    test = _Counting()
    gate = CameraGate(test, clear_s=1.0, rejoin_s=0.0)  # the returning camera at once
    res, trusted = gate.update(0.0, ("kinect_v2", "xbox360"))
    assert res.flagged and trusted == ("xbox360",) and test.updates == 1
    res, trusted = gate.update(0.5, ("xbox360",))  # one camera: no test
    assert res is None and trusted == ("xbox360",) and test.resets == 1
    for k in range(10):  # quiet, but only 0.9 s
        res, trusted = gate.update(0.6 + 0.1 * k, ("kinect_v2", "xbox360"))
    assert trusted == ("xbox360",)
    _, trusted = gate.update(1.7, ("kinect_v2", "xbox360"))  # 1.1 s of agreement
    assert trusted == ("kinect_v2", "xbox360")
    assert CameraGate().update(0.0, ("xbox360",)) == (None, ("xbox360",))  # no test at all


class _Quiet:
    """A disagreement test that never flags; counts its runs."""

    def __init__(self):
        self.updates = self.resets = 0

    def update(self, t):
        from fusion_svc.central.gate.base import Disagreement

        self.updates += 1
        return Disagreement(0.0, 10.0, False, 0.0, 0.0, None)

    def reset(self):
        self.resets += 1


def test_a_returning_camera_waits_out_its_warm_up_before_it_rejoins():
    from fusion_svc.central.gate.camera_gate import CameraGate

    both, xbox = ("xbox360", "kinect_v2"), ("xbox360",)
    test = _Quiet()
    gate = CameraGate(test, rejoin_s=30.0)
    assert gate.update(0.0, xbox) == (None, xbox)  # at a start, each joins when it comes
    assert gate.update(0.5, both)[1] == both and test.updates == 1
    gate.update(10.0, xbox)  # kinect_v2's tracker restarts...
    _, trusted = gate.update(12.0, both)  # ...and is back: it waits, xbox360 carries on
    assert trusted == xbox and gate.rejoining == {"kinect_v2": 42.0} and test.updates == 1
    assert gate.update(41.9, both)[1] == xbox and test.updates == 1  # no test without it
    res, trusted = gate.update(42.0, both)
    assert trusted == both and res is not None and test.updates == 2 and not gate.rejoining
    # gone again during its wait: the wait starts afresh when it comes back
    gate.update(50.0, xbox)
    gate.update(51.0, both)
    gate.update(60.0, xbox)
    gate.update(61.0, both)
    assert gate.rejoining == {"kinect_v2": 91.0}
    # the other camera gone: the returning one is needed now, and rejoins at once
    assert gate.update(62.0, ("kinect_v2",))[1] == ("kinect_v2",) and not gate.rejoining
    # both back together after both were gone: as at a start, no wait
    gate.update(70.0, ())
    assert gate.update(71.0, both)[1] == both
    with pytest.raises(ValueError, match="rejoin_s"):
        CameraGate(rejoin_s=-1.0)


def _restart_with_warm_up_drift(seed, rejoin_s):
    """Ticks of central's gate over a run in which the v2 tracker dies at 10 s and is back at
    12 s, its depth drifting by the simulated testbed's warm-up (3 mm, decaying with 10 s):
    ``(ticks flagged after the restart, trusted cameras at the end)``."""
    import dataclasses
    import math

    from fusion_svc.bench.scenarios import Scenario, simulate_frames, static_truth
    from fusion_svc.bench.scoring import arrivals
    from fusion_svc.central.gate.camera_gate import CameraGate
    from fusion_svc.central.gate.cusum import CusumDisagreement
    from fusion_svc.central.gate.health import SafetyMonitor
    from fusion_svc.config import SimConfig

    sim = SimConfig()
    sc = Scenario("restart", static_truth, duration_s=45.0, dropout=("kinect_v2", 10.0, 12.0))
    frames = []
    for f in simulate_frames(sc, seed=seed):
        if f.sensor == "kinect_v2" and f.t_capture >= 12.0:
            dd = sim.warmup_drift_mm * math.exp(-(f.t_capture - 12.0) / sim.warmup_tau_s)
            f = dataclasses.replace(f, x=(f.x[0] + dd, f.x[1]), z=f.z and f.z + dd)
        frames.append(f)
    test, safety = CusumDisagreement(), SafetyMonitor(timeout_s=0.5)
    gate = CameraGate(test, rejoin_s=rejoin_s)
    flagged, trusted = 0, ()
    for t, new in arrivals(sc, frames):
        for f in new:
            safety.add(f)
            test.add(f)
        res, trusted = gate.update(t, safety.assess(t).healthy)
        flagged += res is not None and res.flagged and t > 12.0
    return flagged, trusted


def test_a_restarted_camera_does_not_hold_the_beam_for_disagreeing():
    # without the wait (rejoin_s 0), the warm-up drift trips the CUSUM test after the
    # restart on some seeds: the beam was held for "cameras disagree"
    runs = {r: [_restart_with_warm_up_drift(seed, r) for seed in range(4)] for r in (0.0, 30.0)}
    assert sum(f for f, _ in runs[0.0]) > 0
    assert all(f == 0 for f, _ in runs[30.0])
    assert all(trusted == ("xbox360", "kinect_v2") for _, trusted in runs[30.0])  # rejoined
