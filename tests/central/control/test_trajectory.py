"""The reference trajectory: rate and acceleration limits, arrival, reversal."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.central.control.trajectory import Trajectory, TrajectoryState
from fusion_svc.errors import ConfigError

DT = 0.048


def _run(tr: Trajectory, targets, n: int, r0: float = 700.0) -> np.ndarray:
    s, rows = TrajectoryState(r0), [(r0, 0.0)]
    for k in range(n):
        s = tr.step(s, targets(k), DT)
        rows.append((s.r_mm, s.v_mm_s))
    return np.array(rows)


@pytest.mark.parametrize("dist", [10.0, -10.0, 1.0, 0.05], ids=["raise", "lower", "short", "tiny"])
def test_a_move_keeps_its_limits_and_arrives(dist):
    tr = Trajectory(v_max_mm_s=3.3, a_max_mm_s2=3.3)
    a = _run(tr, lambda k: 700.0 + dist, 400)
    v = np.diff(a[:, 0]) / DT
    assert np.all(np.abs(v) <= 3.3 + 1e-9)
    assert np.all(np.abs(np.diff(a[:, 1])) <= 3.3 * DT + 1e-9)
    arrived = np.flatnonzero((a[:, 0] == 700.0 + dist) & (a[:, 1] == 0.0))
    assert arrived.size and np.all(a[arrived[0] :, 0] == 700.0 + dist)  # and stays
    assert arrived[0] * DT == pytest.approx(tr.duration_s(dist), abs=3 * DT)
    assert np.all(np.sign(a[1:, 0] - 700.0) * np.sign(dist) >= 0)  # no move the wrong way


def test_a_reversed_set_point_mid_move_stays_within_the_limits():
    tr = Trajectory(v_max_mm_s=3.3, a_max_mm_s2=3.3)
    a = _run(tr, lambda k: 690.0 if k < 40 else 705.0, 400)
    assert np.all(np.abs(np.diff(a[:, 1])) <= 3.3 * DT + 1e-9)
    assert np.all(np.abs(a[:, 1]) <= 3.3 + 1e-9)
    assert a[-1, 0] == 705.0 and a[-1, 1] == 0.0
    assert tr.settled(TrajectoryState(705.0), 705.0) and not tr.settled(
        TrajectoryState(704.0), 705.0
    )


def test_bad_limits_are_refused():
    with pytest.raises(ConfigError, match="v_max_mm_s"):
        Trajectory(v_max_mm_s=0.0, a_max_mm_s2=1.0)
    with pytest.raises(ConfigError, match="a_max_mm_s2"):
        Trajectory(v_max_mm_s=1.0, a_max_mm_s2=float("nan"))
