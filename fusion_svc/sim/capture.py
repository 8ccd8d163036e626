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

The tracker reaches this module only by name, from the source registry
(:data:`fusion_svc.local_tracker.capture.SOURCES`), so the product imports nothing of the sim.
"""

from __future__ import annotations

import dataclasses
import logging
import os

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

    def _truth(self) -> WorldState:
        s = self.world.read()
        if s is None:
            if not self._warned:
                log.warning(
                    "%s: no sim world state in %s yet; rendering the rest depth "
                    "%.1f mm until the actuator's sim backend writes it",
                    self.sensor,
                    self.world.path,
                    self.config.sim.rest_mm,
                )
                self._warned = True
            return WorldState(t=0.0, depth_mm=self.config.sim.rest_mm)
        return s

    def read(self) -> RGBDFrame:
        """Wait for the next deadline, read the truth, render (never ends: no None)."""
        t = self.pacer.wait()
        if self._t0 is None:
            self._t0 = t
        s = self._truth()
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
