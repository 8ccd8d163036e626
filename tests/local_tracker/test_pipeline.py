"""Tests of the per-frame chain (fusion_svc/local_tracker/pipeline.py) on rendered frames."""

import dataclasses

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.local_tracker.capture import RGBDFrame
from fusion_svc.local_tracker.kf import LocalKF
from fusion_svc.local_tracker.pipeline import TrackerPipeline
from fusion_svc.sim.camera import SimCamera
from tests.conftest import shared_data

CFG = Config()
CFG = dataclasses.replace(
    CFG, tracker=dataclasses.replace(CFG.tracker, warmup_s=0.2, lost_after_s=0.2)
)


def _frames(sensor, truth, n, t0=0.0, **render):
    cam = SimCamera(sensor, CFG.tracker.sensors[sensor], CFG.sim)
    rng = np.random.default_rng(5)
    for i in range(n):
        f = cam.render(truth, 100.0, rng, **render)
        yield RGBDFrame(f.colour, f.depth_mm, t0 + i / 30.0, f.colour_to_depth, truth_mm=f.truth_mm)


@pytest.mark.parametrize("sensor", ["xbox360", "kinect_v2"])
def test_tracks_the_truth(sensor):
    pipe = TrackerPipeline(sensor, CFG)
    steps = [pipe.process(f) for f in _frames(sensor, 705.0, 40)]
    assert steps[0].phase.state == "warming_up" and steps[-1].phase.state == "tracking"
    assert all(s.detection.found for s in steps)
    est = np.array([s.track.x[0] for s in steps[10:]])
    assert abs(est.mean() - 705.0) < 3.0
    assert steps[-1].track.t == pytest.approx(39 / 30.0)


def test_lost_face_predicts_then_loses_then_reinitialises():
    pipe = TrackerPipeline("xbox360", CFG)
    good = list(_frames("xbox360", 700.0, 12))
    for f in good:
        s = pipe.process(f)
    assert s.phase.state == "tracking"
    blank = [
        RGBDFrame(
            np.full_like(f.colour, 120), f.depth_mm, f.t_capture + 12 / 30.0, f.colour_to_depth
        )
        for f in good[:9]
    ]
    states = []
    for f in blank:
        s = pipe.process(f)
        states.append(s.phase.state)
        assert s.z is None and not s.updated
    assert states[0] == "searching" and states[-1] == "lost"
    held = s.track
    back = pipe.process(next(_frames("xbox360", 650.0, 1, t0=2.0)))
    assert back.phase.state == "tracking" and back.track.x == (back.z, 0.0)  # re-initialised
    assert held.x[0] != back.track.x[0]


def test_depth_log_frames_bypass_vision_and_are_calibrated():
    cfg = dataclasses.replace(
        CFG,
        tracker=dataclasses.replace(
            CFG.tracker,
            sensors={
                "xbox360": dataclasses.replace(CFG.tracker.sensors["xbox360"], depth_offset_mm=10.0)
            },
        ),
    )
    pipe = TrackerPipeline("xbox360", cfg)
    s = pipe.process(RGBDFrame(None, None, 0.0, z_mm=690.0))
    assert s.detection is None and s.z == 700.0 and s.track.x == (700.0, 0.0)


def test_gate_counts_rejected_measurements():
    pipe = TrackerPipeline("kinect_v2", CFG, kf=LocalKF(sigma_a2=2000, R_mm2=60, gate_nis=9))
    pipe.process(RGBDFrame(None, None, 0.0, z_mm=700.0))
    s = pipe.process(RGBDFrame(None, None, 0.033, z_mm=800.0))
    assert s.track.rejected and not s.updated and pipe.rejected == 1


def test_time_going_back_is_refused():
    pipe = TrackerPipeline("kinect_v2", CFG)
    pipe.process(RGBDFrame(None, None, 5.0, z_mm=700.0))
    with pytest.raises(ValueError, match="older than the track"):
        pipe.process(RGBDFrame(None, None, 4.0, z_mm=700.0))


def test_frozen_frames_are_not_measured_again():
    pipe = TrackerPipeline("kinect_v2", CFG)
    f = next(_frames("kinect_v2", 700.0, 1))
    first = pipe.process(f)
    again = pipe.process(dataclasses.replace(f, t_capture=f.t_capture + 1 / 30))
    assert first.updated and first.detection is not None
    assert again.detection is None and again.z is None and not again.updated
    assert pipe.frozen == 1 and again.track.t == pytest.approx(f.t_capture + 1 / 30)


@pytest.mark.parametrize(
    "name, sensor, n, max_ratio",
    [
        ("v2_raw_face_depth_mm.csv", "kinect_v2", 1063, 0.2),
        ("xbox_raw_face_depth_mm.csv", "xbox360", 4489, 0.4),
    ],
    ids=["v2", "xbox"],
)
def test_filter_on_real_static_logs_reduces_variance(name, sensor, n, max_ratio):
    """Real camera noise (srs2015 static logs) through the local filter at 30 Hz."""
    path = shared_data("sensor_logs", "static", name)
    z = np.loadtxt(path)[:n]
    pipe = TrackerPipeline(sensor, Config())
    x = np.array(
        [
            pipe.process(RGBDFrame(None, None, k / 30.0, z_mm=float(v))).track.x[0]
            for k, v in enumerate(z)
        ]
    )
    raw, filt = z[30:].var(), x[30:].var()
    assert filt < max_ratio * raw
    assert abs(x[30:].mean() - z[30:].mean()) < 1.0


def _lost_pipeline():
    pipe = TrackerPipeline("kinect_v2", CFG)
    for k in range(10):  # a moving head, measured (depth-log frames: no vision needed)
        s = pipe.process(RGBDFrame(None, None, k / 30.0, z_mm=700.0 + 3.0 * k))
    assert s.phase.state == "tracking"
    k = 10
    while s.phase.state != "lost":
        s = pipe.process(RGBDFrame(None, None, k / 30.0))
        k += 1
    return pipe, s, k


def test_a_lost_track_is_reported_predicted_to_the_frame_time():
    pipe, s, k = _lost_pipeline()
    frozen = pipe.track
    later = pipe.process(RGBDFrame(None, None, k / 30.0 + 1.0))
    assert later.phase.state == "lost" and pipe.track is frozen  # the filter does not coast
    assert later.track.t == later.t  # x, P valid at t_capture
    dt = later.t - frozen.t
    assert later.track.x[0] == pytest.approx(frozen.x[0] + frozen.x[1] * dt)
    assert later.track.P[0][0] > frozen.P[0][0] and later.track.K is None
    assert later.track == pipe.kf.predict(frozen, later.t)


def test_a_track_lost_for_long_is_no_track():
    pipe, s, k = _lost_pipeline()
    assert pipe.process(RGBDFrame(None, None, k / 30.0 + 600.0)).track is None
    back = pipe.process(RGBDFrame(None, None, k / 30.0 + 601.0, z_mm=650.0))
    assert back.updated and back.track.x == (650.0, 0.0)  # re-initialised
