"""``fusion-svc bench tracker --json OUT``: detection speed and rate, three ways, side by side.

On the same seeded sim sequences (:mod:`fusion_svc.sim.scenes`) for each sensor, in one run:

- ``naive``: full-frame search at the tracker's input resolution (640×480 Xbox, 960×540 v2:
  the v2's 1920×1080 downscaled as the tracker receives it), ``scaleFactor`` 1.1,
  ``minNeighbors`` 2, min size 30×30 — how the original CPU tracker searched;
- ``downsampled``: full search on the image shrunk by ``TrackerConfig.downsample``, the
  configured Haar parameters;
- ``roi``: the tracker's detector (:class:`~fusion_svc.local_tracker.detect.FaceDetector` with
  ROI tracking of the face and eyes), every full search inline (``tracker --inline-search``);
- ``roi_background``: the same with the full searches in the background worker (the tracker
  process's default), frames paced at the sensor's rate (the worker's search has the time a
  real camera gives it); its ``ms_*`` are the time the frame itself waits.

Each mode runs the whole detector (grey, equalise, resize, face, eyes), timed per frame
(rendering excluded). Per mode: ``ms_median``, ``ms_p95``, ``fps`` (= 1000 / mean ms, the rate
the detector alone sustains), ``detect_rate`` (frames whose face box overlaps the true one with
IoU ≥ 0.5), plus ``frames`` and ``detect_rate_by_sequence``. ``roi_speedup`` is
naive ms_median / roi ms_median, ``hard_detect_rate`` the ROI detection rate over the harder
sequences. With several ``--backends`` the top-level ``sensors`` is the first backend's and
``by_backend`` holds them all.

``frame_path`` (per sensor, CPU backend): a tracker process's whole per-frame path, as
:mod:`fusion_svc.local_tracker.loop` runs it (sim render, the
:class:`~fusion_svc.local_tracker.pipeline.TrackerPipeline` with the background worker, the
track frame and its msgpack bytes), ``--path-frames`` frames of each sequence paced at the
sensor's rate (the first frame of each, whose full search is inline by design, left out),
in ms, ``{"p50", "p99", "mean"}``: ``cpu_ms`` of ``render`` (the simulator; a real camera's
driver does this work elsewhere) and ``tracker`` (the rest: the real tracker's cost),
``stage_ms``, the wall time of ``render``, ``detect``, ``depth``, ``kf`` and ``frame`` (track
frame + msgpack); ``worker_cpu_ms_per_frame``, the background search thread's CPU per frame;
``wall_ms``, capture → track frame built (render included, as ``bench latency``'s ``tracker``
block counts it), ``{"p50", "p99"}``. Wall times depend on what else the machine runs; the CPU
times much less.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..config import SENSORS, Config, load_config
from ..local_tracker.backends import BACKENDS, available_backends, make_backend, opencl_info
from ..local_tracker.detect import FaceDetector
from ..sim.camera import SimCamera
from ..sim.scenes import HARD_SEQUENCES, SEQUENCES, render_sequence
from .common import cpu_model

__all__ = ["add_arguments", "run", "MODES", "iou", "mode_config", "bench_sensor", "cpu_name"]

log = logging.getLogger(__name__)

MODES = ("naive", "downsampled", "roi", "roi_background")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument(
        "--config",
        default=os.environ.get("FUSION_SVC_CONFIG"),
        help="TOML configuration file (default: built-in defaults)",
    )
    p.add_argument("--sensors", default=",".join(SENSORS), help="comma-separated sensors")
    p.add_argument(
        "--sequences",
        default="static," + ",".join(HARD_SEQUENCES),
        help="comma-separated sim sequences (default: all)",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=150,
        help="frames per sequence for downsampled/roi (default 150)",
    )
    p.add_argument(
        "--naive-frames",
        type=int,
        default=20,
        help="frames per sequence for the slow naive mode (default 20)",
    )
    p.add_argument(
        "--backends",
        default="cpu",
        help="comma-separated backends to run (cpu, opencl, cuda, or 'available')",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="OpenCV threads (default 1, as in the tracker process)",
    )
    p.add_argument("--seed", type=int, default=2015, help="noise seed of the sequences")
    p.add_argument(
        "--path-frames",
        type=int,
        default=60,
        help="frames per sequence of the frame_path block (default 60; 0: skip it)",
    )


def iou(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
    """Intersection over union of two (x, y, w, h) boxes."""
    iw = max(0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    ih = max(0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = iw * ih
    return inter / float(a[2] * a[3] + b[2] * b[3] - inter)


def mode_config(mode: str, config: Config) -> tuple[Config, bool]:
    """(configuration, ROI on) of a benchmark mode."""
    t = config.tracker
    if mode == "naive":
        t = dataclasses.replace(
            t, downsample=1.0, scale_factor=1.1, min_neighbors=2, min_face_px=30
        )
        return dataclasses.replace(config, tracker=t), False
    if mode == "downsampled":
        return config, False
    if mode in ("roi", "roi_background"):
        return config, True
    raise ValueError(f"mode: expected one of {MODES}, found {mode!r}")


def _summary(ms: list[float], hits: list[bool]) -> dict[str, float]:
    a = np.asarray(ms)
    return {
        "ms_median": round(float(np.median(a)), 3),
        "ms_p95": round(float(np.percentile(a, 95)), 3),
        "ms_p99": round(float(np.percentile(a, 99)), 3),
        "ms_max": round(float(a.max()), 3),
        "fps": round(1000.0 / float(a.mean()), 1),
        "detect_rate": round(float(np.mean(hits)), 4),
        "frames": int(a.size),
    }


def bench_sensor(
    sensor: str,
    config: Config,
    backend: str,
    sequences: list[str],
    *,
    frames: int,
    naive_frames: int,
    seed: int,
) -> dict[str, Any]:
    """The three modes on ``sequences`` for one sensor and backend."""
    cam = SimCamera(sensor, config.tracker.sensors[sensor], config.sim)
    out: dict[str, Any] = {}
    for mode in MODES:
        cfg, roi = mode_config(mode, config)
        n = naive_frames if mode == "naive" else frames
        ms: list[float] = []
        hits: list[bool] = []
        by_seq: dict[str, float] = {}
        background = mode == "roi_background"
        period = 1.0 / config.tracker.sensors[sensor].fps
        for name in sequences:
            det = FaceDetector(
                cfg.tracker,
                cfg.tracker.sensors[sensor],
                backend=make_backend(backend),
                roi=roi,
                background=background,
            )
            seq_hits = []
            t_next = time.perf_counter()
            for f in render_sequence(cam, name, n, np.random.default_rng([seed, len(name)])):
                if background:  # a camera's pace: the worker runs between frames
                    t_next = max(t_next + period, time.perf_counter())
                    time.sleep(max(0.0, t_next - time.perf_counter()))
                t0 = time.perf_counter()
                d = det.detect(f.colour)
                ms.append((time.perf_counter() - t0) * 1e3)
                seq_hits.append(d.face is not None and iou(d.face, f.face_box) >= 0.5)
            det.close()
            hits += seq_hits
            by_seq[name] = round(float(np.mean(seq_hits)), 4)
            print(
                f"  {sensor} {backend} {mode:11s} {name:9s} detect {by_seq[name]:.3f}",
                file=sys.stderr,
                flush=True,
            )
        out[mode] = _summary(ms, hits) | {"detect_rate_by_sequence": by_seq}
    out["roi_speedup"] = round(out["naive"]["ms_median"] / out["roi"]["ms_median"], 1)
    for key, mode in (
        ("hard_detect_rate", "roi"),
        ("hard_detect_rate_background", "roi_background"),
    ):
        hard = [out[mode]["detect_rate_by_sequence"][s] for s in sequences if s in HARD_SEQUENCES]
        out[key] = round(float(np.mean(hard)), 4) if hard else None
    return out


def _stats(v: list[float]) -> dict[str, float]:
    a = np.asarray(v) * 1e3
    return {
        "p50": round(float(np.median(a)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "mean": round(float(a.mean()), 3),
    }


def bench_frame_path(
    sensor: str, config: Config, sequences: list[str], *, frames: int, seed: int
) -> dict[str, Any]:
    """The tracker's per-frame path by stage (module docstring, ``frame_path``)."""
    from ..local_tracker.capture import RGBDFrame
    from ..local_tracker.loop import track_frame
    from ..local_tracker.pipeline import TrackerPipeline
    from ..wire import encode

    scfg = config.tracker.sensors[sensor]
    cam = SimCamera(sensor, scfg, config.sim)
    period = 1.0 / scfg.fps
    stage: dict[str, list[float]] = {k: [] for k in ("render", "detect", "depth", "kf", "frame")}
    cpu: dict[str, list[float]] = {"render": [], "tracker": []}
    wall: list[float] = []
    worker_s, n = 0.0, 0
    for name in sequences:
        det = FaceDetector(config.tracker, scfg, background=True)
        worker = det.worker
        assert worker is not None  # background=True with ROI tracking
        pipe = TrackerPipeline(sensor, config, detector=det)
        w0 = worker.cpu_time()
        frames_it = render_sequence(cam, name, frames, np.random.default_rng([seed, len(name)]))
        t_next = time.monotonic()
        try:
            for k in range(frames):
                t_next = max(t_next + period, time.monotonic())
                time.sleep(max(0.0, t_next - time.monotonic()))
                t_cap, c0 = time.monotonic(), time.thread_time()
                f = next(frames_it)
                t1, c1 = time.monotonic(), time.thread_time()
                step = pipe.process(RGBDFrame(f.colour, f.depth_mm, t_cap, f.colour_to_depth))
                t2 = time.monotonic()
                out = track_frame(
                    step,
                    sensor=sensor,
                    src=f"tracker.{sensor}",
                    seq=k,
                    t_send=time.monotonic(),
                    R=scfg.R_mm2,
                    fps=scfg.fps,
                    detector=det.backend.name,
                )
                wall.append(out.t_send - t_cap)
                encode(out)
                t3, c3 = time.monotonic(), time.thread_time()
                if k == 0:  # the start-up frame: its full search is inline by design
                    continue
                stage["render"].append(t1 - t_cap)
                stage["detect"].append(step.ms_detect * 1e-3)
                stage["depth"].append(step.ms_depth * 1e-3)
                stage["kf"].append(step.ms_kf * 1e-3)
                stage["frame"].append(t3 - t2)
                cpu["render"].append(c1 - c0)
                cpu["tracker"].append(c3 - c1)
            worker.wait(10.0)
            worker_s += worker.cpu_time() - w0
        finally:
            det.close()
        n += frames - 1
    return {
        "cpu_ms": {k: _stats(v) for k, v in cpu.items()},
        "stage_ms": {k: _stats(v) for k, v in stage.items()},
        "worker_cpu_ms_per_frame": round(worker_s / max(n, 1) * 1e3, 3),
        "wall_ms": {k: v for k, v in _stats(wall).items() if k != "mean"},
        "frames": n,
    }


def cpu_name() -> str:
    """CPU model and count, e.g. ``AMD EPYC ×2``."""
    return f"{cpu_model()} ×{os.cpu_count()}"


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    config = load_config(args.config)
    sensors = [s for s in args.sensors.split(",") if s]
    sequences = [s for s in args.sequences.split(",") if s]
    for s in sensors:
        if s not in SENSORS:
            raise ConfigError(f"--sensors: expected names in {SENSORS}, found {s!r}")
    for s in sequences:
        if s not in SEQUENCES:
            raise ConfigError(f"--sequences: expected names in {tuple(SEQUENCES)}, found {s!r}")
    backends = (
        list(available_backends())
        if args.backends == "available"
        else [b for b in args.backends.split(",") if b]
    )
    for b in backends:
        if b not in BACKENDS or b == "auto":
            raise ConfigError(f"--backends: expected cpu, opencl, cuda or 'available', found {b!r}")
        make_backend(b)  # refuse an unusable one before the long run
    if args.frames < 10 or args.naive_frames < 2:
        raise ConfigError("--frames must be >= 10 and --naive-frames >= 2")
    cv2.setNumThreads(max(1, args.threads))
    by_backend = {}
    for b in backends:
        by_backend[b] = {
            s: bench_sensor(
                s,
                config,
                b,
                sequences,
                frames=args.frames,
                naive_frames=args.naive_frames,
                seed=args.seed,
            )
            for s in sensors
        }
    paths = (
        {
            s: bench_frame_path(s, config, sequences, frames=args.path_frames, seed=args.seed)
            for s in sensors
        }
        if args.path_frames > 0
        else {}
    )
    ocl = opencl_info()
    doc = {
        "frame_path": paths,
        "sensors": by_backend[backends[0]],
        "backend": backends[0],
        "cpu": cpu_name(),
        "by_backend": by_backend,
        "threads": max(1, args.threads),
        "sequences": sequences,
        "opencv": cv2.__version__,
        "opencl": dataclasses.asdict(ocl),
        "iou_threshold": 0.5,
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    for b, res in by_backend.items():
        for s, r in res.items():
            print(
                f"{b} {s}: "
                + "  ".join(
                    f"{m} {r[m]['ms_median']:.2f} ms (p95 {r[m]['ms_p95']:.2f}) "
                    f"detect {r[m]['detect_rate']:.3f}"
                    for m in MODES
                )
                + f"  speedup {r['roi_speedup']}x  hard {r['hard_detect_rate']}"
            )
    for s, r in paths.items():
        c = r["cpu_ms"]
        print(
            f"frame path {s}: cpu render (sim) {c['render']['p50']:.2f} ms, tracker "
            f"{c['tracker']['p50']:.2f} ms (p99 {c['tracker']['p99']:.2f}), worker "
            f"{r['worker_cpu_ms_per_frame']:.2f} ms/frame; wall p50 {r['wall_ms']['p50']:.2f} "
            f"p99 {r['wall_ms']['p99']:.2f} ms"
        )
    return 0
