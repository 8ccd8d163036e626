"""Tests of the Kinect-360 disparity model (fusion_svc/kinect360.py)."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc import kinect360 as k3


def test_model_round_trip_and_step() -> None:
    raw = np.arange(300, 1000)
    mm = k3.raw11_depth_mm(raw)
    assert np.all(np.diff(mm) > 0)  # farther = larger disparity value
    np.testing.assert_array_equal(k3.mm_to_raw11(mm), raw)
    # step at 700 mm: dz/draw = -a z² ≈ 1.5 mm
    r = int(k3.mm_to_raw11(700.0))
    assert 1.3 < k3.raw11_depth_mm(r + 1) - k3.raw11_depth_mm(r) < 1.7
    assert int(k3.mm_to_raw11(0.0)) == k3.RAW11_INVALID
    assert float(k3.raw11_depth_mm(k3.RAW11_INVALID)) == 0.0


def test_depths_beyond_the_model_range_are_invalid() -> None:
    raw = np.arange(0, k3.RAW11_INVALID + 1)
    z = k3.raw11_depth_mm(raw)
    assert z.max() <= k3.MAX_MM and np.all(z[raw >= 1053] == 0.0)
    assert np.all(z[raw < 1000] > 0.0)


def test_lut_is_the_rounded_model() -> None:
    raw = np.arange(0, 2100, dtype=np.uint16)
    expected = np.rint(k3.raw11_depth_mm(np.minimum(raw, k3.RAW11_INVALID)))
    np.testing.assert_array_equal(k3.raw11_to_mm(raw), expected)
    assert k3.raw11_to_mm(np.array([2047, 3000], np.uint16)).tolist() == [0, 0]
    assert k3.raw11_to_mm(raw).dtype == np.uint16
    with pytest.raises(ValueError):
        k3.raw11_lut()[0] = 1  # read-only


@pytest.mark.parametrize(
    "depth_mm", [450.0, 700.0, 1200.0, 3000.0], ids=["near", "head", "couch", "far"]
)
def test_raw_round_trip_is_within_half_a_quantisation_step(depth_mm: float) -> None:
    raw = k3.mm_to_raw11(np.array([depth_mm]))
    step = float(k3.raw11_depth_mm(raw + 1)[0] - k3.raw11_depth_mm(raw - 1)[0]) / 2
    assert abs(float(k3.raw11_to_mm(raw)[0]) - depth_mm) <= step / 2 + 0.5


def test_raw11_to_mm_refuses_other_dtypes() -> None:
    with pytest.raises(ValueError, match="uint16"):
        k3.raw11_to_mm(np.zeros((2, 2), np.int32))
