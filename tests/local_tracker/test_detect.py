"""Tests of face/eye detection (fusion_svc/local_tracker/detect.py) on rendered frames."""

import dataclasses
import sys

import numpy as np
import pytest

from fusion_svc.config import SENSORS, Config
from fusion_svc.errors import ConfigError
from fusion_svc.local_tracker.detect import (
    CpuBackend,
    FaceDetector,
    load_cascade,
    pick_eyes,
    roi_window,
    size_range,
)
from fusion_svc.local_tracker.search_worker import SearchWorker, box_iou
from fusion_svc.sim.camera import SimCamera

CFG = Config()


def _iou(a, b):
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = max(0, min(ax + aw, bx + bw) - max(ax, bx))
    ih = max(0, min(ay + ah, by + bh) - max(ay, by))
    return iw * ih / (aw * ah + bw * bh - iw * ih)


@pytest.fixture(scope="module")
def cameras():
    return {s: SimCamera(s, CFG.tracker.sensors[s], CFG.sim) for s in SENSORS}


@pytest.mark.parametrize("sensor", SENSORS)
@pytest.mark.parametrize("depth_mm", [650.0, 700.0, 750.0], ids=["650", "700", "750"])
def test_finds_face_and_eyes(cameras, sensor, depth_mm):
    f = cameras[sensor].render(depth_mm, 60.0, np.random.default_rng(0))
    det = FaceDetector(CFG.tracker, CFG.tracker.sensors[sensor]).detect(f.colour)
    assert det.found and det.searched == "full" and det.backend == "cpu"
    assert _iou(det.face, f.face_box) > 0.7
    assert len(det.eyes) >= 1
    for ex, ey in det.eyes:
        assert min(np.hypot(ex - tx, ey - ty) for tx, ty in f.eyes) < 0.06 * f.face_box[2]
    assert det.ms > 0 and det.ms >= det.ms_face


def test_roi_search_after_the_first_frame_and_full_every_n(cameras):
    tracker = dataclasses.replace(CFG.tracker, full_search_every=3)
    det = FaceDetector(tracker, CFG.tracker.sensors["xbox360"])
    rng = np.random.default_rng(0)
    kinds = [
        det.detect(cameras["xbox360"].render(700.0 + i, 60, rng).colour).searched for i in range(6)
    ]
    assert kinds == ["full", "roi", "roi", "roi", "full", "roi"]


def test_loss_falls_back_to_a_full_search(cameras):
    det = FaceDetector(CFG.tracker, CFG.tracker.sensors["kinect_v2"])
    rng = np.random.default_rng(0)
    assert det.detect(cameras["kinect_v2"].render(700.0, 60, rng).colour).found
    # the head moved far sideways: not in the ROI window, found by the full search
    moved = cameras["kinect_v2"].render(700.0, 60, rng, lateral_mm=250.0)
    d = det.detect(moved.colour)
    assert d.found and d.searched == "full" and _iou(d.face, moved.face_box) > 0.7
    blank = np.full_like(moved.colour, 128)
    d = det.detect(blank)
    assert not d.found and d.eyes == () and d.face_centre is None


def test_no_roi_option_always_searches_everything(cameras):
    det = FaceDetector(CFG.tracker, CFG.tracker.sensors["xbox360"], roi=False)
    f = cameras["xbox360"].render(700.0, 60, np.random.default_rng(0))
    assert [det.detect(f.colour).searched for _ in range(2)] == ["full", "full"]


def test_roi_window_and_size_range():
    assert roi_window((100, 50, 40, 40), 0.5, (240, 320)) == (80, 30, 80, 80)
    assert roi_window((0, 0, 40, 40), 0.5, (240, 320)) == (0, 0, 60, 60)
    assert roi_window((300, 220, 40, 40), 0.5, (240, 320)) == (280, 200, 40, 40)
    assert size_range(50) == (41, 60)  # ROI_SCALE_RANGE = 1.2
    assert size_range(50, factor=1.25) == (40, 63)
    assert size_range(20, min_px=30) == (30, 31)


def test_pick_eyes_one_per_side():
    boxes = [(10, 10, 20, 20), (12, 11, 18, 18), (60, 12, 19, 19), (40, 40, 5, 5)]
    assert pick_eyes(boxes, 45.0) == ((10, 10, 20, 20), (60, 12, 19, 19))
    assert pick_eyes([], 45.0) == ()


def test_bad_cascade_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_cascade("haarcascade_nothing.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<opencv_storage></opencv_storage>")
    with pytest.raises(ConfigError, match="not a valid OpenCV cascade"):
        load_cascade(str(bad))


def test_roi_miss_is_retried_at_full_resolution(cameras):
    det = FaceDetector(CFG.tracker, CFG.tracker.sensors["xbox360"])
    rng = np.random.default_rng(0)
    det.detect(cameras["xbox360"].render(700.0, 60, rng).colour)
    real = det._roi_search
    sizes = []

    def miss_when_downsampled(img, last):
        sizes.append(img.shape)
        return [] if img.shape == (240, 320) else real(img, last)

    det._roi_search = miss_when_downsampled
    f = cameras["xbox360"].render(700.0, 60, rng)
    d = det.detect(f.colour)
    assert sizes == [(240, 320), (480, 640)]
    assert d.searched == "roi" and _iou(d.face, f.face_box) > 0.7


class _Recording(CpuBackend):
    """The CPU backend, recording each call's (min_size, max_size); ``miss`` makes the calls
    with those sizes find nothing."""

    def __init__(self, miss=()):
        self.calls, self.miss = [], set(miss)

    def detect(self, cascade, img, *, scale_factor, min_neighbors, min_size, max_size=0):
        self.calls.append((min_size, max_size))
        if (min_size, max_size) in self.miss:
            return []
        return super().detect(
            cascade,
            img,
            scale_factor=scale_factor,
            min_neighbors=min_neighbors,
            min_size=min_size,
            max_size=max_size,
        )


@pytest.mark.parametrize("sensor", SENSORS)
def test_roi_searches_the_narrow_sizes_first_and_the_whole_range_on_a_miss(cameras, sensor):
    from fusion_svc.local_tracker.detect import ROI_NARROW_RANGE, ROI_SCALE_RANGE

    rng = np.random.default_rng(0)
    frames = [cameras[sensor].render(700.0, 60, rng) for _ in range(3)]
    rec = _Recording()
    det = FaceDetector(CFG.tracker, CFG.tracker.sensors[sensor], backend=rec, eyes=False)
    det.detect(frames[0].colour)  # the full search
    w = det._last[2]
    narrow = size_range(w, factor=ROI_NARROW_RANGE, min_px=CFG.tracker.min_face_px)
    wide = size_range(w, factor=ROI_SCALE_RANGE, min_px=CFG.tracker.min_face_px)
    assert narrow[0] > wide[0] and narrow[1] < wide[1]
    rec.calls.clear()
    d = det.detect(frames[1].colour)  # found on the narrow sizes: one cascade call
    assert [c[0] for c in rec.calls] == [narrow[0]] and d.searched == "roi"
    assert _iou(d.face, frames[1].face_box) > 0.7
    w = det._last[2]
    narrow = size_range(w, factor=ROI_NARROW_RANGE, min_px=CFG.tracker.min_face_px)
    wide = size_range(w, factor=ROI_SCALE_RANGE, min_px=CFG.tracker.min_face_px)
    rec.calls.clear()
    rec.miss = {(narrow[0], m) for m in range(narrow[1] + 1)}  # whatever the clipped max is
    d = det.detect(frames[2].colour)  # the narrow sizes miss: the whole range, same window
    assert [c[0] for c in rec.calls] == [narrow[0], wide[0]]
    assert d.searched == "roi" and _iou(d.face, frames[2].face_box) > 0.7


def _background(tracker=CFG.tracker, sensor="xbox360"):
    return FaceDetector(tracker, CFG.tracker.sensors[sensor], background=True)


def test_background_first_frame_inline_then_a_faceless_start_searches_in_the_worker(cameras):
    det = _background()
    try:
        rng = np.random.default_rng(0)
        blank = np.full((480, 640, 3), 128, np.uint8)
        first = det.detect(blank)  # the first search runs in the frame (nothing to delay)
        assert not first.found and first.searched == "full" and det.worker.searches == 0
        f = cameras["xbox360"].render(700.0, 60, rng)
        d = det.detect(f.colour)
        assert not d.found and d.searched == "none" and det.worker.busy  # not in this frame
        assert det.worker.wait(10.0) and det.worker.searches == 1
        d = det.detect(cameras["xbox360"].render(700.0, 60, rng).colour)
        assert d.found and d.searched == "roi" and _iou(d.face, f.face_box) > 0.7
        assert len(d.eyes) >= 1
    finally:
        det.close()


def test_background_periodic_search_leaves_the_frame_on_its_roi(cameras):
    det = _background(dataclasses.replace(CFG.tracker, full_search_every=3))
    try:
        rng = np.random.default_rng(0)
        det.detect(cameras["xbox360"].render(700.0, 60, rng).colour)
        det.worker.wait(10.0)
        kinds = []
        for i in range(7):
            kinds.append(det.detect(cameras["xbox360"].render(700.0 + i, 60, rng).colour))
            det.worker.wait(10.0)
        assert [d.searched for d in kinds] == ["roi"] * 7 and all(d.found for d in kinds)
        assert det.worker.searches == 2  # two periodic ones (the first frame's was inline)
    finally:
        det.close()


def test_background_loss_is_found_again_by_the_worker(cameras):
    det = _background(sensor="kinect_v2")
    try:
        rng = np.random.default_rng(0)
        cam = cameras["kinect_v2"]
        assert det.detect(cam.render(700.0, 60, rng).colour).found
        assert det.detect(cam.render(700.0, 60, rng).colour).found
        moved = cam.render(700.0, 60, rng, lateral_mm=250.0)
        d = det.detect(moved.colour)  # out of the ROI window: no face in this frame
        assert not d.found and d.searched == "roi" and det.worker.busy
        det.worker.wait(10.0)
        d = det.detect(cam.render(700.0, 60, rng, lateral_mm=250.0).colour)
        assert d.found and _iou(d.face, moved.face_box) > 0.6
    finally:
        det.close()


def test_search_worker_survives_a_failing_search():
    from fusion_svc.local_tracker.search_worker import SearchWorker

    calls = []

    def search(img):
        calls.append(img.shape)
        if len(calls) == 1:
            raise ValueError("bad image")
        return [(1, 2, 3, 4)]

    w = SearchWorker(search)
    try:
        assert w.take() is None
        assert w.submit(np.zeros((4, 4), np.uint8)) and w.wait(5.0)
        assert w.take() == [] and w.errors == 1 and w.take() is None
        assert w.submit(np.zeros((4, 4), np.uint8)) and w.wait(5.0)
        assert w.take() == [(1, 2, 3, 4)] and w.searches == 2
    finally:
        w.close()
    assert not w.submit(np.zeros((4, 4), np.uint8))  # closed


def _nice_of(tid):
    import os

    return os.getpriority(os.PRIO_PROCESS, tid)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice is Linux's")
def test_search_worker_runs_below_the_callers_priority():
    import threading

    from fusion_svc.local_tracker.search_worker import WORKER_NICE, SearchWorker

    me = _nice_of(threading.get_native_id())
    w = SearchWorker(lambda img: [])
    try:
        assert w.native_id is not None and w.native_id != threading.get_native_id()
        assert (
            _nice_of(w.native_id) == min(19, me + WORKER_NICE) and w.nice == min(19, me + 10) - me
        )
        assert _nice_of(threading.get_native_id()) == me  # the caller's thread is untouched
    finally:
        w.close()
    same = SearchWorker(lambda img: [], nice=0)
    try:
        assert same.nice == 0 and _nice_of(same.native_id) == me
    finally:
        same.close()
    with pytest.raises(ValueError, match="nice: expected an integer 0..19, found 25"):
        SearchWorker(lambda img: [], nice=25)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread CPU clock")
def test_search_worker_reports_its_own_cpu_time():
    import time

    def busy(img):  # 50 ms of CPU in the worker thread
        t0 = time.thread_time()
        while time.thread_time() - t0 < 0.05:
            pass
        return []

    w = SearchWorker(busy)
    try:
        before, mine = w.cpu_time(), time.thread_time()
        assert w.submit(np.zeros((4, 4), np.uint8)) and w.wait(10.0)
        assert w.cpu_time() - before >= 0.045
        assert time.thread_time() - mine < 0.045  # not this thread's
    finally:
        w.close()


def test_background_result_replaces_the_roi_face_only_when_nothing_overlaps_it(cameras):
    det = _background()
    try:
        rng = np.random.default_rng(0)
        f = cameras["xbox360"].render(700.0, 60, rng)
        assert det.detect(f.colour).found
        face = det._last
        x, y, w, h = face
        stale = (x + w // 4, y, w, h)  # the same face, a few frames back: kept the ROI's
        det.worker._result = [stale]
        det.detect(cameras["xbox360"].render(700.0, 60, rng).colour)
        assert box_iou(det._last, face) > 0.7
        far = (0, 0, w, h)  # the full search sees a face only elsewhere: the ROI's is dropped
        det.worker._result = [far]
        d = det.detect(cameras["xbox360"].render(700.0, 60, rng).colour)
        assert not d.found and det._roi_missed  # the ROI now looks in the top-left corner
    finally:
        det.close()
