"""Tests of the synthetic RGB-D cameras (fusion_svc/sim/camera.py)."""

import dataclasses
import math

import numpy as np
import pytest

from fusion_svc.config import SENSORS, Config
from fusion_svc.local_tracker.capture import map_colour_to_depth
from fusion_svc.local_tracker.depth import window_median
from fusion_svc.sim.camera import SimCamera, camera_model

CFG = Config()


def _camera(sensor, **sim):
    return SimCamera(sensor, CFG.tracker.sensors[sensor], dataclasses.replace(CFG.sim, **sim))


def _eye_depth(frame):
    pts = [map_colour_to_depth(x, y, frame.colour_to_depth) for x, y in frame.eyes]
    return window_median(frame.depth_mm, pts, window_px=5, min_mm=400, max_mm=4500)


@pytest.mark.parametrize(
    "sensor, colour, depth",
    [("xbox360", (480, 640, 3), (480, 640)), ("kinect_v2", (540, 960, 3), (424, 512))],
    ids=SENSORS,
)
def test_sizes_types_and_mapping(sensor, colour, depth):
    f = _camera(sensor).render(700.0, 60.0, np.random.default_rng(0))
    assert f.colour.shape == colour and f.colour.dtype == np.uint8
    assert f.depth_mm.shape == depth and f.depth_mm.dtype == np.uint16
    m = camera_model(sensor, CFG.tracker.sensors[sensor])
    # the colour principal point maps to the depth principal point
    xd, yd = map_colour_to_depth(*m.colour_centre, f.colour_to_depth)
    assert (xd, yd) == pytest.approx(m.depth_centre)
    # the head is nearer than the background at the face centre
    x, y, w, h = f.face_box
    xd, yd = map_colour_to_depth(x + w / 2, y + h / 2, f.colour_to_depth)
    assert abs(int(f.depth_mm[int(yd), int(xd)]) - 700) < 20
    assert f.depth_mm[5, 5] > 800 or f.depth_mm[5, 5] == 0


@pytest.mark.parametrize("sensor", SENSORS)
def test_face_scales_with_depth_and_follows_lateral(sensor):
    cam, rng = _camera(sensor), np.random.default_rng(0)
    near, far = cam.render(650.0, 60, rng), cam.render(750.0, 60, rng)
    assert near.face_box[2] / far.face_box[2] == pytest.approx(750 / 650, rel=0.03)
    moved = cam.render(700.0, 60, rng, lateral_mm=50.0)
    still = cam.render(700.0, 60, rng)
    shift = cam.model.colour_focal_px * 50.0 / 700.0
    assert moved.face_box[0] - still.face_box[0] == pytest.approx(shift, abs=2)
    rolled = cam.render(700.0, 60, rng, roll_deg=8.0)
    (lx, ly), (rx, ry) = rolled.eyes
    assert math.degrees(math.atan2(ry - ly, rx - lx)) == pytest.approx(
        math.degrees(
            math.atan2(still.eyes[1][1] - still.eyes[0][1], still.eyes[1][0] - still.eyes[0][0])
        )
        + 8.0,
        abs=0.5,
    )


@pytest.mark.parametrize("sensor", SENSORS)
def test_measured_depth_variance_matches_config(sensor):
    """Window-median depth at the eyes: variance ≈ SimConfig.noise_var_mm2 (fixed seed)."""
    cam, rng = _camera(sensor, dropout_prob=0.0), np.random.default_rng(7)
    z = np.array([_eye_depth(cam.render(700.0, 1e3, rng)) for _ in range(300)])
    target = CFG.sim.noise_var_mm2[sensor]
    assert z.var() == pytest.approx(target, rel=0.25)
    assert z.mean() == pytest.approx(700.0, abs=1.0)


def test_slow_error_keeps_the_variance_and_is_not_white():
    """Part of the variance slow (the real Xbox's fit): the same total, but 1 s means vary
    several times what white noise would give; the slow path is a function of time."""
    cam = _camera(
        "xbox360",
        dropout_prob=0.0,
        noise_slow_var_mm2={"xbox360": 5.56},
        noise_slow_tau_s={"xbox360": 1.31},
    )
    rng = np.random.default_rng(8)
    z = np.array([_eye_depth(cam.render(700.0, 60 + k / 30, rng)) for k in range(900)])
    assert z.var() == pytest.approx(CFG.sim.noise_var_mm2["xbox360"], rel=0.3)
    means = z.reshape(30, 30).mean(axis=1)
    assert means.var(ddof=1) > 2.5 * z.var() / 30
    assert cam._slow(61.0) == cam._slow(61.0) != cam._slow(62.0)


def test_slow_path_is_a_function_of_time_and_holds_little():
    from fusion_svc.sim.camera import _SlowPath

    ts = [0.0, 0.5, 99.99, 100.0, 250.0, 3600.0]
    fwd = _SlowPath(2.2, 35.0, (1, 2))
    a = [fwd(t) for t in ts]
    back = _SlowPath(2.2, 35.0, (1, 2))
    assert [back(t) for t in reversed(ts)][::-1] == a
    assert len(fwd._ends) == 37  # one float per 100 s chunk, after an hour
    assert abs(fwd(100.0) - fwd(99.99)) < 0.2  # continuous across a chunk's end


def test_slow_path_is_stationary_gauss_markov():
    """Over 40 seeds, 1 s apart (a 2.3 s τ): the variance and lag-one correlation of the
    model, also across the 100 s chunks' ends."""
    from fusion_svc.sim.camera import _SlowPath

    var, tau = 0.77, 2.3
    paths = [_SlowPath(var, tau, (s, 9)) for s in range(40)]
    b = np.array([[p(float(t)) for t in range(400)] for p in paths])
    assert np.var(b) == pytest.approx(var, rel=0.06)
    lag1 = np.mean(b[:, :-1] * b[:, 1:]) / np.mean(b * b)
    assert lag1 == pytest.approx(math.exp(-1 / tau), abs=0.03)
    ends = b[:, 99::100][:, :3]  # t = 99, 199, 299 s and the next second
    nxt = b[:, 100::100][:, :3]
    assert np.mean(ends * nxt) / np.mean(b * b) == pytest.approx(math.exp(-1 / tau), abs=0.12)


@pytest.mark.parametrize(
    "sim,match",
    [
        (
            {"noise_slow_var_mm2": {"xbox360": 30.0}, "noise_slow_tau_s": {"xbox360": 1.0}},
            "0 < var <= sim.noise_var_mm2",
        ),
        ({"noise_slow_var_mm2": {"xbox360": 3.0}}, "sim.noise_slow_tau_s expected the sensors"),
    ],
    ids=["more-than-total", "no-tau"],
)
def test_bad_slow_error_settings_are_refused(sim, match):
    from fusion_svc.config import config_from_dict
    from fusion_svc.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        config_from_dict({"sim": sim})


def test_slow_error_needs_room_in_the_variance():
    from fusion_svc.errors import ConfigError

    with pytest.raises(ConfigError, match="sim.noise_slow_var_mm2.kinect_v2: expected less"):
        _camera(
            "kinect_v2", noise_slow_var_mm2={"kinect_v2": 11.5}, noise_slow_tau_s={"kinect_v2": 1.0}
        )


def test_seeded_frames_repeat():
    a = _camera("xbox360").render(700.0, 1.0, np.random.default_rng(3))
    b = _camera("xbox360").render(700.0, 1.0, np.random.default_rng(3))
    np.testing.assert_array_equal(a.depth_mm, b.depth_mm)
    np.testing.assert_array_equal(a.colour, b.colour)


def test_dropout_leaves_no_valid_face_depth():
    cam, rng = _camera("kinect_v2", dropout_prob=0.999), np.random.default_rng(0)
    f = cam.render(700.0, 60.0, rng)
    assert f.dropout and _eye_depth(f) is None


def test_warmup_drift_decays():
    cam = _camera("kinect_v2", dropout_prob=0.0, warmup_drift_mm=6.0, warmup_tau_s=10.0)
    rng = np.random.default_rng(1)
    early = np.mean([_eye_depth(cam.render(700.0, 0.0, rng)) for _ in range(60)])
    late = np.mean([_eye_depth(cam.render(700.0, 100.0, rng)) for _ in range(60)])
    assert early - 700.0 == pytest.approx(6.0, abs=1.5)
    assert late - 700.0 == pytest.approx(0.0, abs=1.5)


def test_bad_truth_is_refused():
    with pytest.raises(ValueError, match="truth_mm"):
        _camera("xbox360").render(float("nan"), 0.0, np.random.default_rng(0))


@pytest.mark.parametrize("sensor", SENSORS)
def test_cached_face_patches_draw_the_same_pixels_and_stay_bounded(sensor):
    from fusion_svc.sim.camera import PATCH_CACHE

    warm = _camera(sensor)
    poses = [(700.0 + 3.5 * k, 4.0 * (k % 3), 0.5 * (k % 2)) for k in range(PATCH_CACHE + 4)]
    for z, lat, roll in poses:  # fill the cache past its size, then render each pose again
        warm.render(z, 5.0, np.random.default_rng(0), lateral_mm=lat, roll_deg=roll)
    assert len(warm._patch_cache) == PATCH_CACHE
    for z, lat, roll in reversed(poses):  # hits (the newest) and evicted ones (the oldest)
        again = warm.render(z, 5.0, np.random.default_rng(0), lateral_mm=lat, roll_deg=roll)
        fresh = _camera(sensor).render(
            z, 5.0, np.random.default_rng(0), lateral_mm=lat, roll_deg=roll
        )
        np.testing.assert_array_equal(again.colour, fresh.colour)
        np.testing.assert_array_equal(again.depth_mm, fresh.depth_mm)
    assert len(warm._patch_cache) == PATCH_CACHE


def test_a_face_outside_the_image_leaves_the_background():
    cam = _camera("xbox360")
    f = cam.render(700.0, 5.0, np.random.default_rng(0), lateral_mm=5000.0)
    np.testing.assert_array_equal(f.colour, cam._bg_colour)


def test_xbox_depth_is_quantised_to_the_disparity_model():
    from fusion_svc.kinect360 import mm_to_raw11, raw11_depth_mm

    f = _camera("xbox360", dropout_prob=0.0).render(700.0, 100.0, np.random.default_rng(4))
    v = f.depth_mm[f.depth_mm > 0].astype(np.float64)
    np.testing.assert_array_equal(v, np.rint(raw11_depth_mm(mm_to_raw11(v))))
