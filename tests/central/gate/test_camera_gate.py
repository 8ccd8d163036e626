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
    gate = CameraGate(test, clear_s=1.0)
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
