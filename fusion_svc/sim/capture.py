"""``--source sim[:SEQUENCE]``: the simulated camera behind the capture interface.

Reads the true head pose from the shared world state (``<fifo_dir>/sim.world``, written by the
actuator's sim backend) at capture time and renders a frame with
:class:`~fusion_svc.sim.camera.SimCamera`. With a sequence name (``sim:hard``, see
:mod:`fusion_svc.sim.scenes`), that sequence's head translation/roll is added to the world's
pose and its image effects (lighting, blur, noise, occlusion, frozen camera) are applied; the
depth stays the world's truth. Frames are paced by
:class:`~fusion_svc.local_tracker.pacing.Pacer` (absolute deadlines ``1/fps`` apart, the schedule
restarting when the loop falls more than one period behind); ``t_capture`` is the time the frame
was rendered.

The camera never makes a depth up: while no world state has been written yet, it renders the
head at rest with an all-invalid depth image (0 everywhere, ``truth_mm = None``), so the tracker
measures nothing and says so (``warming_up``) instead of tracking a made-up 700 mm; such frames
count in ``counters()["world_missing"]``. A read that found the writer mid-write for longer
than :data:`~fusion_svc.sim.world.WAIT_S` reuses the last good state
(``counters()["world_read_failures"]``).

The tracker reaches this module only by name, from the source registry
(:data:`fusion_svc.local_tracker.capture.SOURCES`), so the product imports nothing of the sim.
"""

from __future__ import annotations

import dataclasses
import logging
import os

import numpy as np

from ..config import Config
from ..errors import ConfigError
from ..local_tracker.capture import RGBDFrame
from ..local_tracker.pacing import Pacer
from .camera import SimCamera
from .scenes import SEQUENCES, apply_effects, sequence_step
from .world import WorldReader, WorldState, world_path

__all__ = ["SimSource", "open_source"]

log = logging.getLogger(__name__)


class SimSource:
    """The simulated camera of ``sensor`` as a :class:`~fusion_svc.local_tracker.capture.Source`."""

    def __init__(
        self,
        sensor: str,
        config: Config,
        fifo_dir: str | os.PathLike,
        *,
        rate_hz: float | None = None,
        sequence: str | None = None,
    ) -> None:
        if sequence is not None and sequence not in SEQUENCES:
            raise ConfigError(
                f"--source sim:{sequence}: unknown sequence (valid: {', '.join(SEQUENCES)})"
            )
        self.sequence = sequence
        self._k = 0
        self._last: RGBDFrame | None = None
        self.sensor = sensor
        self.config = config
        self.camera = SimCamera(sensor, config.tracker.sensors[sensor], config.sim)
        self.rng = self.camera.rng()
        self.world = WorldReader(world_path(fifo_dir))
        self.pacer = Pacer(rate_hz or config.tracker.sensors[sensor].fps)
        self._t0: float | None = None
        self._warned = False
        self._missing = 0

    def _truth(self) -> WorldState | None:
        s = self.world.read()
        if s is None:
            self._missing += 1
            if not self._warned:
                log.warning(
                    "%s: no sim world state in %s yet; rendering frames without a valid "
                    "depth until the actuator's sim backend writes it",
                    self.sensor,
                    self.world.path,
                )
                self._warned = True
        return s

    def counters(self) -> dict[str, int]:
        """``world_read_failures``: reads that reused the last good world state (the writer
        was mid-write for too long); ``world_missing``: frames rendered with no world state
        (all-invalid depth)."""
        return {"world_read_failures": self.world.failures, "world_missing": self._missing}

    def read(self) -> RGBDFrame:
        """Wait for the next deadline, read the truth, render (never ends: no None)."""
        t = self.pacer.wait()
        if self._t0 is None:
            self._t0 = t
        s = self._truth()
        frame = self._render(t, s or WorldState(t=0.0, depth_mm=self.config.sim.rest_mm))
        if s is None:  # no truth: nothing valid to measure (never a made-up depth)
            frame = dataclasses.replace(
                frame, depth_mm=np.zeros_like(frame.depth_mm), truth_mm=None
            )
            if self.sequence is not None:
                self._last = frame  # a frozen camera repeats this one, not the rest depth
        return frame

    def _render(self, t: float, s: WorldState) -> RGBDFrame:
        if self.sequence is None:
            f = self.camera.render(
                s.depth_mm, t - self._t0, self.rng, lateral_mm=s.lateral_mm, roll_deg=s.roll_deg
            )
            return RGBDFrame(
                colour=f.colour,
                depth_mm=f.depth_mm,
                t_capture=t,
                colour_to_depth=f.colour_to_depth,
                truth_mm=f.truth_mm,
            )
        pose, fx = sequence_step(self.sequence, self._k, self.pacer.rate_hz)
        self._k += 1
        if fx.frozen and self._last is not None:  # the camera repeats its last buffer
            return dataclasses.replace(self._last, t_capture=t, truth_mm=s.depth_mm)
        f = self.camera.render(
            s.depth_mm,
            t - self._t0,
            self.rng,
            lateral_mm=s.lateral_mm + pose.lateral_mm,
            roll_deg=s.roll_deg + pose.roll_deg,
        )
        self._last = RGBDFrame(
            colour=apply_effects(f.colour, f.face_box, fx, self.rng),
            depth_mm=f.depth_mm,
            t_capture=t,
            colour_to_depth=f.colour_to_depth,
            truth_mm=f.truth_mm,
        )
        return self._last

    def close(self) -> None:
        self.world.close()


def open_source(
    arg: str | None,
    *,
    sensor: str,
    config: Config,
    fifo_dir: str | os.PathLike,
    rate_hz: float | None,
) -> SimSource:
    """Factory used by :func:`fusion_svc.local_tracker.capture.open_source` for ``sim``
    (``arg``: a sequence name)."""
    return SimSource(sensor, config, fifo_dir, rate_hz=rate_hz, sequence=arg)
