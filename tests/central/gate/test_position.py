"""The position gate: start-up and settling holds, the confidence rule, hysteresis."""

from __future__ import annotations

import pytest

from fusion_svc.central.gate.position import PositionGate
from fusion_svc.errors import ConfigError


def _gate(**kw) -> PositionGate:
    return PositionGate(**({"tolerance_mm": 1.0, "z": 1.0, "settle_s": 1.0} | kw))


def test_the_beam_is_held_after_a_start_until_the_head_has_settled_in_tolerance():
    g = _gate()
    assert g.update(0.0, 701.2, 0.3, 700.0, moving=False).startswith("startup")
    assert g.update(0.5, 700.5, 0.3, 700.0, moving=False).startswith("startup")  # inside now
    assert g.update(1.4, 700.5, 0.3, 700.0, moving=False).startswith("startup")  # 0.9 s
    assert g.update(1.5, 700.5, 0.3, 700.0, moving=False) == ""  # 1.0 s inside
    g.reset()
    assert g.update(2.0, 700.0, 0.3, 700.0, moving=False).startswith("startup")


def test_noise_within_the_confidence_bound_does_not_hold_an_error_beyond_it_does():
    g = _gate(settle_s=0.0)
    assert g.update(0.0, 700.0, 0.3, 700.0, moving=False) == ""
    # 1.2 mm off, but σ = 0.3: 1.2 − 0.3 < 1 → not confidently out of tolerance
    assert g.update(0.1, 701.2, 0.3, 700.0, moving=False) == ""
    # 1.4 mm off: 1.4 − 0.3 > 1 → held, the reason named
    held = g.update(0.2, 701.4, 0.3, 700.0, moving=False)
    assert held.startswith("position") and "1.40 mm" in held and "tolerance 1 mm" in held
    # a less precise estimate needs a larger error before it holds
    g2 = _gate(settle_s=0.0)
    g2.update(0.0, 700.0, 0.3, 700.0, moving=False)
    assert g2.update(0.1, 701.4, 0.6, 700.0, moving=False) == ""


def test_a_position_hold_ends_only_after_settle_s_back_inside():
    g = _gate()
    g.update(0.0, 700.0, 0.2, 700.0, moving=False)
    g.update(1.0, 700.0, 0.2, 700.0, moving=False)  # settled: no hold
    assert g.update(2.0, 701.5, 0.2, 700.0, moving=False).startswith("position")
    # back to 1.1 mm: inside the hold's bound but outside the tolerance: still held
    assert g.update(2.1, 701.1, 0.2, 700.0, moving=False).startswith("position")
    assert g.update(2.2, 700.9, 0.2, 700.0, moving=False).startswith("position")
    assert g.update(3.1, 700.9, 0.2, 700.0, moving=False).startswith("position")  # 0.9 s
    assert g.update(3.2, 700.9, 0.2, 700.0, moving=False) == ""


def test_a_set_point_move_holds_the_beam_until_settled_after_it():
    g = _gate()
    g.update(0.0, 700.0, 0.2, 700.0, moving=False)
    g.update(1.0, 700.0, 0.2, 700.0, moving=False)
    assert g.update(2.0, 699.0, 0.2, 690.0, moving=True).startswith("settling: moving")
    assert g.update(4.0, 690.2, 0.2, 690.0, moving=False).startswith("settling: not yet")
    assert g.update(5.0, 690.2, 0.2, 690.0, moving=False) == ""


@pytest.mark.parametrize(
    "kw",
    [{"tolerance_mm": 0.0}, {"z": -1.0}, {"settle_s": float("nan")}],
    ids=["tolerance", "z", "settle"],
)
def test_bad_settings_are_refused(kw):
    with pytest.raises(ConfigError, match=next(iter(kw))):
        _gate(**kw)
