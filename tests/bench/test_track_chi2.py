"""The χ² track test kept for comparison in the bench (bench/track_chi2.py)."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.bench.track_chi2 import Chi2TrackTest


def _xy(d_mm: float, v: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    return np.array([700.0 + d_mm, v]), np.array([700.0, 0.0])


def test_chi2_before_learning_uses_the_declared_covariance():
    t = Chi2TrackTest(alpha=1e-4)
    T = np.diag([4.0, 16.0])
    r = t.update(*_xy(6.0, 4.0), T)
    assert t.scale == 1.0 and r.statistic == pytest.approx(36.0 / 4.0 + 16.0 / 16.0)
    assert not r.flagged and r.threshold == pytest.approx(18.42, abs=0.01)
    assert t.update(*_xy(9.0), T).flagged
    with pytest.raises(ValueError, match="expected shapes"):
        t.update(np.zeros(3), np.zeros(3), np.eye(3))


def test_chi2_learns_the_scale_flags_a_bias_and_holds_it():
    rng = np.random.default_rng(1)
    t = Chi2TrackTest(alpha=1e-4, min_history=100, guard=40, release=10)
    T = np.diag([9.0, 36.0])  # declared; the real spread is 1 mm and 2 mm/s: 9× too large
    quiet = [t.update(*_xy(rng.normal(0, 1.0), rng.normal(0, 2.0)), T).flagged for _ in range(400)]
    episodes = sum(1 for a, b in zip([False] + quiet, quiet, strict=False) if b and not a)
    assert episodes <= 1  # alpha = 1e-4 per tick; each episode held by the hysteresis
    assert t.scale == pytest.approx(1 / 9, rel=0.25)
    # a 5 mm bias: 5² / (9 · 1/9) = 25 > 18.4, flagged at once; the bias is not learnt
    res = [t.update(*_xy(5.0 + rng.normal(0, 1.0), rng.normal(0, 2.0)), T) for _ in range(50)]
    assert res[0].flagged and sum(r.flagged for r in res) >= 48
    assert t.scale == pytest.approx(1 / 9, rel=0.25)
    # bias gone: the flag drops after `release` quiet ticks, not before
    after = [t.update(*_xy(rng.normal(0, 0.3)), T).flagged for _ in range(30)]
    assert after[:5] == [True] * 5 and not after[-1]


def test_chi2_never_more_sensitive_than_the_floor():
    t = Chi2TrackTest(min_history=1, guard=0, c_min=0.05)
    for _ in range(10):
        t.update(*_xy(0.0), np.eye(2))  # identical tracks: learnt spread 0
    assert t.scale == 0.05
    with pytest.raises(ValueError, match="window"):
        Chi2TrackTest(window=0)
    with pytest.raises(ValueError, match="min_history"):
        Chi2TrackTest(min_history=5000)
