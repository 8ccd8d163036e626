"""``fusion-svc tracker``: one camera's process loop.

::

    source.read() → TrackerPipeline.process() → TrackFrame → FifoWriter(track.<sensor>)
                                                          └→ StatusWriter(tracker.<sensor>), 1 Hz

One ``track`` frame is sent per camera frame, also when the face is lost (then predict only:
``z`` and ``K`` are None, state ``searching`` / ``lost``). ``x, P`` are always valid at the
frame's ``t_capture`` (in ``lost``, the frozen track predicted to it; see
:mod:`.pipeline`). Without a track (before the first measurement, or lost for so long that
the prediction is worthless) the frame carries ``x = [0, 0]`` and :data:`NO_TRACK_VAR` on the
diagonal of ``P`` (state ``warming_up`` or ``lost``), which no consumer may fuse.

Errors: a frame that fails on its own (:data:`FRAME_ERRORS`: a bad image, a frame out of
order) is skipped, counted and logged at most every :data:`LOG_EVERY_S`; the loop never dies
on one. Anything else ends the process: a :class:`~fusion_svc.errors.DeviceError` (a camera
that stopped answering) reaches ``cli.main``, which exits 1, so the supervisor or systemd
restarts the tracker and re-opens the device. Once the first frame is sent, the start-up's
objects are frozen out of the garbage collector (:func:`~fusion_svc.proc.freeze_gc`): a full
collection then no longer walks the modules, and cannot put a pause of tens of ms into a
frame. The loop stops cleanly on SIGTERM/SIGINT, when
the parent goes away, at ``--duration``, or at the end of a finite source. ``--save-frames
DIR`` records the captured frames (:class:`~.frame_saver.FrameSaver`, a background writer).
"""

from __future__ import annotations

import argparse
import logging
import math
import statistics
import time

import cv2

from ..cliargs import add_common
from ..config import SENSORS, load_config
from ..errors import EXIT_OK, ConfigError, DeviceError
from ..pipes import FifoWriter, ensure_dir, pipe_path
from ..proc import Lifecycle, freeze_gc
from ..status import StatusWriter
from ..wire import TrackFrame
from .backends import BACKENDS, make_backend
from .capture import Counted, Source, open_source
from .detect import FaceDetector
from .pipeline import NO_TRACK_VAR, Step, TrackerPipeline

__all__ = [
    "add_arguments",
    "run",
    "track_frame",
    "NO_TRACK_VAR",
    "FRAME_ERRORS",
    "LOG_EVERY_S",
    "RateMeter",
]

log = logging.getLogger(__name__)

#: a repeated warning is logged at most this often, s
LOG_EVERY_S = 5.0
#: failures of one frame, which the loop skips (counted); everything else ends the process
FRAME_ERRORS: tuple[type[Exception], ...] = (ValueError, cv2.error)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sensor", required=True, choices=SENSORS, help="which camera")
    p.add_argument(
        "--source",
        default="sim",
        help="frame source: sim, sim:SEQUENCE (e.g. sim:hard), freenect, "
        "freenect2, replay:PATH, depth-log:PATH (default: sim)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: run until stopped)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="pace the source at HZ instead of its own rate",
    )
    p.add_argument(
        "--detector",
        choices=BACKENDS,
        default=None,
        help="cascade backend (default: tracker.detector of the config, 'cpu'); "
        "'auto' picks cuda, a GPU's opencl or cpu",
    )
    p.add_argument(
        "--save-frames",
        default=None,
        metavar="DIR",
        help="also record every captured frame to DIR (replay with "
        "--source replay:DIR); a slow disk drops frames, never the loop",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="N",
        help="OpenCV worker threads (default 1: four processes share the cores)",
    )
    p.add_argument(
        "--inline-search",
        action="store_true",
        help="run the periodic and the re-detection full-image face searches in the frame "
        "that needs them (default: in a background thread, so no frame waits for one)",
    )
    add_common(p)


class RateMeter:
    """Frame rate from capture timestamps: ``1 / EWMA(Δt)``, Hz (α = 0.1)."""

    def __init__(self, alpha: float = 0.1) -> None:
        self.alpha = alpha
        self._dt: float | None = None
        self._last: float | None = None

    def add(self, t: float) -> float:
        if self._last is not None and t > self._last:
            dt = t - self._last
            self._dt = dt if self._dt is None else self._dt + self.alpha * (dt - self._dt)
        self._last = t
        return self.fps

    @property
    def fps(self) -> float:
        return 0.0 if not self._dt else min(1.0 / self._dt, 10_000.0)


def track_frame(
    step: Step,
    *,
    sensor: str,
    src: str,
    seq: int,
    t_send: float,
    R: float,
    fps: float,
    detector: str,
) -> TrackFrame:
    """The ``track`` frame of one pipeline step (``t_capture = step.t``).

    Raises
    ------
    ValueError
        The step's track is not valid at the step's time (``x, P`` would lie about
        ``t_capture``).
    """
    s = step.track
    if s is not None and s.t != step.t:
        raise ValueError(
            f"track frame: the track is at t = {s.t!r} s, expected the frame's "
            f"t_capture {step.t!r} s"
        )
    if s is None:
        x, P, K = (0.0, 0.0), ((NO_TRACK_VAR, 0.0), (0.0, NO_TRACK_VAR)), None
    else:
        x, P, K = s.x, s.P, (s.K if step.updated else None)
    det = step.detection
    face = None
    if det is not None and det.face is not None:
        face = tuple(max(0, int(v)) for v in det.face)
    z = step.z if step.z is not None and 0.0 <= step.z <= 10_000.0 else None
    return TrackFrame(
        src=src,
        seq=seq,
        t_send=t_send,
        sensor=sensor,
        t_capture=step.t,
        x=x,
        P=P,
        z=z,
        R=R,
        K=K,
        state=step.phase.state,
        face=face,
        fps=fps,
        detector=detector,
    )  # type: ignore[arg-type]


class _Stats:
    """Counters and per-stage times for the status file: the median of each stage over the
    last status period, and the slowest total (``total_max``). ``detect_rate`` is faces found
    per frame searched (frozen and measurement-only frames are not searched);
    ``measure_rate`` is measurements that entered the filter per frame."""

    def __init__(self) -> None:
        self.frames = self.searched = self.faces = self.measured = self.errors = 0
        self.full = self.roi = 0
        self._win: dict[str, list[float]] = {}

    def add_ms(self, **ms: float) -> None:
        for k, v in ms.items():
            self._win.setdefault(k, []).append(v)

    def take_ms(self) -> dict[str, float]:
        out = {k: round(statistics.median(v), 3) for k, v in self._win.items() if v}
        if self._win.get("total"):
            out["total_max"] = round(max(self._win["total"]), 3)
        self._win.clear()
        return out


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    sensor = args.sensor
    name = f"tracker.{sensor}"
    cv2.setNumThreads(max(1, int(args.threads)))
    ensure_dir(args.fifo_dir, group=config.pipes.group or None)
    life = Lifecycle()
    source = open_source(
        args.source, sensor=sensor, config=config, fifo_dir=args.fifo_dir, rate_hz=args.rate
    )
    backend = make_backend(args.detector or config.tracker.detector)
    pipeline = TrackerPipeline(
        sensor,
        config,
        detector=FaceDetector(
            config.tracker,
            config.tracker.sensors[sensor],
            backend=backend,
            background=not getattr(args, "inline_search", False),
        ),
    )
    writer = FifoWriter(
        pipe_path(args.fifo_dir, f"track.{sensor}"), group=config.pipes.group or None
    )
    status = StatusWriter(args.fifo_dir, name, group=config.pipes.group or None)
    saver = None
    if getattr(args, "save_frames", None):
        from .frame_saver import FrameSaver

        saver = FrameSaver(args.save_frames, sensor=sensor)
    meter, stats = RateMeter(), _Stats()
    R = pipeline.sensor_cfg.R_mm2
    t_end = None if args.duration is None else time.monotonic() + args.duration
    last_log = -math.inf
    frozen = False
    last: tuple[Step, float] | None = None  # the last step sent and its fps (the last file)
    clean = False  # the loop ended as asked (duration, a stop, the end of a recording)
    log.info(
        "%s: source %s, detector %s, writing %s",
        name,
        args.source,
        pipeline.detector.backend.name,
        writer.path,
    )
    try:
        while not life.should_stop():
            now = time.monotonic()
            if t_end is not None and now >= t_end:
                break
            try:
                frame = source.read()
                if frame is None:
                    log.info("%s: end of stream", name)
                    break
                t_read = time.monotonic()
                if saver is not None:
                    saver.save(frame)
                step = pipeline.process(frame)
                frame_out = track_frame(
                    step,
                    sensor=sensor,
                    src=name,
                    seq=writer.next_seq,
                    t_send=time.monotonic(),
                    R=R,
                    fps=meter.add(step.t),
                    detector=pipeline.detector.backend.name,
                )
            except (DeviceError, ConfigError):
                raise  # the camera or the setup failed, not one frame: exit, get restarted
            except FRAME_ERRORS as exc:  # a bad frame must not stop the loop
                stats.errors += 1
                if now - last_log >= LOG_EVERY_S:
                    last_log = now
                    log.warning(
                        "%s: skipped a bad frame (%d so far): %s: %s",
                        name,
                        stats.errors,
                        type(exc).__name__,
                        exc,
                    )
                time.sleep(0.01)
                continue
            fps, t_send = frame_out.fps, frame_out.t_send
            writer.send(frame_out)
            last = (step, fps)
            if not frozen:  # after the first frame is out (a restart is not delayed by it)
                frozen = True
                log.info("%s: %d start-up objects frozen out of the gc", name, freeze_gc())
            _count(
                stats,
                step,
                capture=(t_read - step.t) * 1e3,
                send=(time.monotonic() - t_send) * 1e3,
                total=(time.monotonic() - step.t) * 1e3,
            )
            now = time.monotonic()
            if status.due(now):  # the fields (and the stage medians) only for a file written
                _write_status(status, now, step, stats, pipeline, writer, fps, args.source, source)
        clean = True
    finally:
        if clean:  # a stop as asked: the last file says so (a crash leaves the running one)
            now = time.monotonic()
            if last is None:
                status.update(now, force=True, state="stopped", sensor=sensor, frames=0)
            else:
                _write_status(
                    status,
                    now,
                    last[0],
                    stats,
                    pipeline,
                    writer,
                    last[1],
                    args.source,
                    source,
                    state="stopped",
                )
        pipeline.detector.close()
        source.close()
        writer.close()
        if saver is not None:
            saver.close()
            log.info(
                "%s: recorded %d frames to %s (%d dropped)",
                name,
                saver.saved,
                args.save_frames,
                saver.dropped,
            )
        log.info(
            "%s: stopped after %d frames (%d sent, %d dropped, %d bad)",
            name,
            stats.frames,
            writer.sent,
            writer.dropped,
            stats.errors,
        )
    return EXIT_OK


def _write_status(
    status: StatusWriter,
    now: float,
    step: Step,
    stats: _Stats,
    pipeline: TrackerPipeline,
    writer: FifoWriter,
    fps: float,
    source_name: str,
    source: Source,
    *,
    state: str | None = None,
) -> None:
    """The status file from the last step; ``state`` (e.g. ``stopped``, the last file, written
    at once) instead of the step's own."""
    status.update(
        now,
        force=state is not None,
        state=state or step.phase.state,
        sensor=pipeline.sensor,
        source=source_name,
        backend=pipeline.detector.backend.name,
        fps=round(fps, 2),
        frames=stats.frames,
        detect_rate=round(stats.faces / max(stats.searched, 1), 4),
        measure_rate=round(stats.measured / stats.frames, 4),
        searches={
            "full": stats.full + (w.searches if (w := pipeline.detector.worker) else 0),
            "roi": stats.roi,
        },
        gated=pipeline.rejected,
        frozen=pipeline.frozen,
        errors=stats.errors,
        sent=writer.sent,
        dropped=writer.dropped,
        unconnected=writer.unconnected,
        ms=stats.take_ms(),
        source_counters=source.counters() if isinstance(source, Counted) else {},
    )


def _count(stats: _Stats, step: Step, **ms: float) -> None:
    stats.frames += 1
    det = step.detection
    if det is not None:
        stats.searched += 1
        stats.faces += det.found
        stats.full += det.searched == "full"
        stats.roi += det.searched == "roi"
        ms |= {"detect": step.ms_detect, "face": det.ms_face, "eyes": det.ms_eyes}
    stats.measured += step.updated
    stats.add_ms(depth=step.ms_depth, kf=step.ms_kf, **ms)
