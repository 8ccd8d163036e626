"""One camera's processing chain, without I/O: frame → detect → depth → local KF → phase.

:class:`TrackerPipeline` is handed its components (a :class:`~.detect.FaceDetector`, a
:class:`~.kf.LocalKF`) and the configuration; :meth:`~TrackerPipeline.process` takes one
:class:`~.capture.RGBDFrame` and returns a :class:`Step`. The process loop
(:mod:`.loop`) owns the source, the pipe and the clocks; the benchmarks and tests use this
class directly.

Policy per frame:

- a frame that carries ``z_mm`` (a depth log) skips the vision stages and is calibrated;
- a frame whose images equal the previous frame's (a frozen camera or driver repeating its
  buffer; compared on a sparse grid, :func:`frame_signature`) is not measured again: it is
  counted in :attr:`TrackerPipeline.frozen` and the filter only predicts (real sensor noise
  makes two genuine frames differ);
- otherwise detect the face, then read the depth at the eyes (:mod:`.depth`);
- the filter starts on the first measurement; on later frames it predicts to ``t_capture`` and
  updates when there is a measurement (predict only when there is none);
- in ``lost`` the filter's track is frozen (the next measurement re-initialises it), but the
  step reports it *predicted to the frame's* ``t_capture`` (:meth:`TrackerPipeline.coast`), so
  ``x, P`` of every step are valid at ``Step.t``: a consumer never mistakes a stale state for a
  current one, and the covariance shows how little the extrapolation is worth. Once the
  predicted depth variance passes :data:`NO_TRACK_VAR` (about a minute lost at the default
  ``σ_a²``) or the depth leaves 0..10 m, the step carries no track at all (``track = None``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..config import Config
from .capture import RGBDFrame
from .depth import calibrate, measure_depth
from .detect import Detection, FaceDetector
from .kf import LocalKF, TrackState
from .state import Phase, next_phase, start

__all__ = ["Step", "TrackerPipeline", "frame_signature", "SIGNATURE_STRIDE", "NO_TRACK_VAR"]

#: grid step of the frozen-frame signature, px
SIGNATURE_STRIDE = 8
#: variance of "no track", mm² and mm²/s²: a track frame without a track carries it on the
#: diagonal of P; a lost track predicted past it is dropped
NO_TRACK_VAR = 1.0e10
#: depths a coasting track may report, mm (the wire's plausible range)
_DEPTH_RANGE_MM = (0.0, 10_000.0)


def frame_signature(frame: RGBDFrame) -> bytes | None:
    """Bytes of the colour and depth images on a ``SIGNATURE_STRIDE`` grid (None: no image)."""
    parts = [
        np.ascontiguousarray(a[::SIGNATURE_STRIDE, ::SIGNATURE_STRIDE]).tobytes()
        for a in (frame.colour, frame.depth_mm)
        if a is not None
    ]
    return b"".join(parts) if parts else None


@dataclass(frozen=True, slots=True)
class Step:
    """The outcome of one frame.

    t : s, capture time; detection : None for measurement-only and frozen frames
    z : float or None, mm, the calibrated measurement of this frame (None: none)
    track : the local track valid at ``t``; None before the first measurement, and in ``lost``
        once the prediction is worthless (see :meth:`TrackerPipeline.coast`)
    phase : the state machine's phase
    updated : True if ``z`` entered the filter (not gated out)
    ms_detect, ms_depth, ms_kf : time per stage, ms
    """

    t: float
    detection: Detection | None
    z: float | None
    track: TrackState | None
    phase: Phase
    updated: bool
    ms_detect: float
    ms_depth: float
    ms_kf: float


class TrackerPipeline:
    """Detect → depth → KF → phase for one sensor.

    Parameters
    ----------
    sensor : ``xbox360`` | ``kinect_v2``
    config : the :class:`~fusion_svc.config.Config`
    detector : the face detector (None: a CPU :class:`~.detect.FaceDetector`)
    kf : the local filter (None: :meth:`~.kf.LocalKF.from_config`)
    """

    def __init__(
        self,
        sensor: str,
        config: Config,
        *,
        detector: FaceDetector | None = None,
        kf: LocalKF | None = None,
    ) -> None:
        self.sensor = sensor
        self.cfg = config.tracker
        self.sensor_cfg = config.tracker.sensors[sensor]
        self.detector = detector or FaceDetector(self.cfg, self.sensor_cfg)
        self.kf = kf or LocalKF.from_config(self.cfg, self.sensor_cfg)
        self.track: TrackState | None = None
        self.phase: Phase | None = None
        self.rejected = 0  # measurements refused by the innovation gate
        self.frozen = 0  # frames equal to the previous one (not measured)
        self._signature: bytes | None = None

    def process(self, frame: RGBDFrame) -> Step:
        """Run one frame through the chain and advance the track and the phase."""
        t = frame.t_capture
        if self.track is not None and t < self.track.t:
            raise ValueError(
                f"{self.sensor}: frame t_capture {t:.6f} s is older than the "
                f"track ({self.track.t:.6f} s)"
            )
        t0 = time.perf_counter()
        det: Detection | None = None
        z: float | None = None
        sig = frame_signature(frame)
        frozen = sig is not None and sig == self._signature
        self._signature = sig
        if frame.z_mm is not None:
            z = calibrate(frame.z_mm, self.sensor_cfg)
        elif frozen:
            self.frozen += 1
        elif frame.colour is not None:
            det = self.detector.detect(frame.colour)
        t1 = time.perf_counter()
        if det is not None and det.found and frame.depth_mm is not None:
            z = measure_depth(frame.depth_mm, det, frame.colour_to_depth, self.cfg, self.sensor_cfg)
        t2 = time.perf_counter()
        phase = self.phase or start(t)
        track = self.track
        updated = False
        if z is not None and (track is None or phase.state == "lost"):
            track, updated = self.kf.init(z, t), True
        elif track is not None and phase.state != "lost":
            track = self.kf.predict(track, t)
            if z is not None:
                track = self.kf.update(track, z)
                updated = not track.rejected
                self.rejected += track.rejected
        phase = next_phase(
            phase, t, updated, warmup_s=self.cfg.warmup_s, lost_after_s=self.cfg.lost_after_s
        )
        self.track, self.phase = track, phase
        if phase.state == "lost" and track is not None:
            track = self.coast(track, t)
        t3 = time.perf_counter()
        return Step(
            t, det, z, track, phase, updated, (t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3
        )

    def coast(self, track: TrackState, t: float) -> TrackState | None:
        """The frozen ``track`` predicted to ``t`` (s) for reporting, or None when that
        prediction is worthless: depth variance above :data:`NO_TRACK_VAR` (it grows as
        ``σ_a² Δt⁴ / 4``) or depth outside 0..10 000 mm."""
        p = self.kf.predict(track, t)
        lo, hi = _DEPTH_RANGE_MM
        if not (p.P[0][0] <= NO_TRACK_VAR and lo <= p.x[0] <= hi):
            return None
        return p
