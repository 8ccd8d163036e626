"""Tests of the depth extraction (fusion_svc/local_tracker/depth.py)."""

import dataclasses

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.local_tracker.depth import (
    calibrate,
    measure_depth,
    measurement_points,
    window_median,
)
from fusion_svc.local_tracker.detect import Detection

CFG = Config().tracker
KW = dict(window_px=5, min_mm=400.0, max_mm=4500.0)


def _img(value=0):
    return np.full((40, 60), value, np.uint16)


def test_median_of_one_window():
    d = _img(1000)
    d[8:13, 18:23] = np.arange(700, 725).reshape(5, 5)
    assert window_median(d, [(20, 10)], **KW) == 712.0


def test_invalid_and_out_of_range_pixels_are_ignored():
    d = _img(1000)
    d[8:13, 18:23] = 700
    d[8, 18:23] = 0  # invalid
    d[9, 18:20] = 300  # below depth_min
    d[12, 18:23] = 5000  # above depth_max
    d[10, 18] = 760
    assert window_median(d, [(20, 10)], **KW) == 700.0
    d[9:12, 18:23] = 0
    assert window_median(d, [(20, 10)], **KW) is None  # no valid pixel: a dropout


def test_windows_are_pooled_and_clipped_at_the_border():
    d = _img(0)
    d[0:3, 0:3] = 650  # only 3x3 of the corner window is inside the image
    d[18:23, 38:43] = 660
    assert window_median(d, [(0, 0)], **KW) == 650.0
    # 9 pixels at 650 + 25 at 660: median 660
    assert window_median(d, [(0, 0), (40, 20)], **KW) == 660.0
    assert window_median(d, [(-50, -50)], **KW) is None


def test_calibration_and_eye_or_face_points():
    s = dataclasses.replace(CFG.sensors["xbox360"], depth_scale=1.02, depth_offset_mm=-5.0)
    assert calibrate(700.0, s) == pytest.approx(709.0)
    with_eyes = Detection((10, 10, 20, 20), ((14.0, 15.0), (26.0, 15.0)), "full", 0.0)
    no_eyes = Detection((10, 10, 20, 20), (), "full", 0.0)
    assert measurement_points(with_eyes) == ((14.0, 15.0), (26.0, 15.0))
    assert measurement_points(no_eyes) == ((20.0, 20.0),)
    assert measurement_points(Detection(None, (), "full", 0.0)) == ()


def test_measure_depth_maps_colour_to_depth():
    # depth image at half the colour resolution, shifted by (3, 2) px
    d = _img(1000)
    d[8:13, 10:15] = 700  # around depth pixel (12, 10)
    det = Detection((0, 0, 40, 40), ((18.0, 16.0),), "roi", 0.0)  # (0.5·18+3, 0.5·16+2)
    sensor = dataclasses.replace(CFG.sensors["kinect_v2"], depth_offset_mm=2.0)
    assert measure_depth(d, det, (0.5, 0.5, 3.0, 2.0), CFG, sensor) == 702.0
    assert measure_depth(d, Detection(None, (), "full", 0.0), (1, 1, 0, 0), CFG, sensor) is None
    assert measure_depth(_img(0), det, (0.5, 0.5, 3.0, 2.0), CFG, sensor) is None


def test_bad_image_is_refused():
    with pytest.raises(ValueError, match="2-D"):
        window_median(np.zeros((4, 4, 3), np.uint16), [(1, 1)], **KW)
