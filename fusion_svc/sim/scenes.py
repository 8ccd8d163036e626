"""Scripted sim sequences, from easy to hard, for the tracker tests and benchmarks.

A sequence is a pure function of the frame index ``k`` (at ``fps``): the true pose
(:class:`Pose`: depth, lateral offset, roll) and the image effects (:class:`Effects`) applied
to the rendered colour image:

- ``lighting``: ``I' = g·I + b``, a slow gain swing ``g ∈ [0.65, 1.25]``, offset ``b ∈ [−10, 10]``;
- ``blur``: Gaussian blur, σ 0.6..1.3 px (defocus / motion);
- ``noise``: additive Gaussian sensor noise, σ = 8 grey levels;
- ``occlusion``: a dark block over the lower left of the face (a hand at the cheek, a mask
  edge), up to 30 % of the face width, below the eyes;
- translation and roll of a few degrees (``moving``);
- ``frozen``: the camera repeats its previous frame (the same colour *and* depth images) for
  runs of frames.

``hard`` combines all of them. :func:`render_sequence` yields the frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterator

import cv2
import numpy as np

from .camera import SimCamera, SimFrame

__all__ = [
    "Pose",
    "Effects",
    "SEQUENCES",
    "HARD_SEQUENCES",
    "sequence_step",
    "apply_effects",
    "render_sequence",
]


@dataclass(frozen=True, slots=True)
class Pose:
    """depth_mm : true depth; lateral_mm : sideways offset; roll_deg : head roll."""

    depth_mm: float
    lateral_mm: float = 0.0
    roll_deg: float = 0.0


@dataclass(frozen=True, slots=True)
class Effects:
    """gain, bias : lighting ``g·I + b``; blur_sigma_px : Gaussian blur σ (0: none);
    noise_sigma : additive noise σ, grey levels; occlusion : fraction of the face box width
    covered from its left edge, in the lower half of the face (0: none); frozen : repeat the
    previous frame."""

    gain: float = 1.0
    bias: float = 0.0
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0
    occlusion: float = 0.0
    frozen: bool = False


def _breathing(t: float) -> float:
    return 700.0 + 1.5 * math.sin(2 * math.pi * t / 4.0)


def _moving(t: float) -> Pose:
    return Pose(
        700.0 + 40.0 * math.sin(2 * math.pi * t / 12.0),
        20.0 * math.sin(2 * math.pi * t / 7.0),
        4.0 * math.sin(2 * math.pi * t / 9.0),
    )


def _lighting(t: float) -> Effects:
    return Effects(
        gain=0.95 + 0.3 * math.sin(2 * math.pi * t / 6.0),
        bias=10.0 * math.sin(2 * math.pi * t / 4.0),
    )


def _blur(t: float) -> Effects:
    return Effects(blur_sigma_px=0.6 + 0.7 * abs(math.sin(2 * math.pi * t / 5.0)))


def _occlusion(t: float) -> Effects:
    return Effects(occlusion=0.2 + 0.1 * math.sin(2 * math.pi * t / 3.0))


def _frozen(k: int) -> bool:
    return k % 45 >= 40  # 5 repeated frames every 1.5 s at 30 Hz


def _hard(k: int, t: float) -> tuple[Pose, Effects]:
    light, blur, occ = _lighting(t), _blur(t), _occlusion(t)
    return _moving(t), Effects(
        light.gain, light.bias, blur.blur_sigma_px, 5.0, occ.occlusion, _frozen(k)
    )


#: name → step(k, t) → (Pose, Effects)
SEQUENCES: dict[str, Callable[[int, float], tuple[Pose, Effects]]] = {
    "static": lambda k, t: (Pose(_breathing(t)), Effects()),
    "moving": lambda k, t: (_moving(t), Effects()),
    "lighting": lambda k, t: (Pose(_breathing(t)), _lighting(t)),
    "blur": lambda k, t: (Pose(_breathing(t)), _blur(t)),
    "noise": lambda k, t: (Pose(_breathing(t)), Effects(noise_sigma=8.0)),
    "occlusion": lambda k, t: (Pose(_breathing(t)), _occlusion(t)),
    "frozen": lambda k, t: (Pose(_breathing(t)), Effects(frozen=_frozen(k))),
    "hard": _hard,
}
#: the sequences the issue calls "harder"
HARD_SEQUENCES = ("moving", "lighting", "blur", "noise", "occlusion", "frozen", "hard")


def sequence_step(name: str, k: int, fps: float = 30.0) -> tuple[Pose, Effects]:
    """Pose and effects of frame ``k`` of sequence ``name``."""
    try:
        step = SEQUENCES[name]
    except KeyError:
        raise ValueError(f"sequence: expected one of {tuple(SEQUENCES)}, found {name!r}") from None
    return step(k, k / fps)


def apply_effects(
    colour: np.ndarray, face_box: tuple[int, int, int, int], fx: Effects, rng: np.random.Generator
) -> np.ndarray:
    """The colour image with lighting, occlusion, blur and noise applied (a new array)."""
    out = colour
    if fx.gain != 1.0 or fx.bias != 0.0:
        out = cv2.convertScaleAbs(out, alpha=fx.gain, beta=fx.bias)
    if fx.occlusion > 0:
        out = out.copy() if out is colour else out
        x, y, w, h = face_box
        x1 = int(x + w * fx.occlusion)
        cv2.rectangle(out, (x - w // 3, y + int(0.55 * h)), (x1, y + h + h // 3), (40, 45, 60), -1)
    if fx.blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), fx.blur_sigma_px)
    if fx.noise_sigma > 0:
        n = rng.normal(0.0, fx.noise_sigma, out.shape).astype(np.float32)
        out = np.clip(out + n, 0, 255).astype(np.uint8)
    return out


def render_sequence(
    camera: SimCamera,
    name: str,
    n: int,
    rng: np.random.Generator,
    *,
    fps: float = 30.0,
    t0_s: float = 100.0,
) -> Iterator[SimFrame]:
    """Yield ``n`` frames of sequence ``name`` (camera time starts at ``t0_s``: past warm-up
    drift by default). A frozen frame is the previous frame object again."""
    last: SimFrame | None = None
    for k in range(n):
        pose, fx = sequence_step(name, k, fps)
        if fx.frozen and last is not None:
            yield last
            continue
        f = camera.render(
            pose.depth_mm, t0_s + k / fps, rng, lateral_mm=pose.lateral_mm, roll_deg=pose.roll_deg
        )
        colour = apply_effects(f.colour, f.face_box, fx, rng)
        last = SimFrame(
            colour, f.depth_mm, f.colour_to_depth, f.truth_mm, f.face_box, f.eyes, f.dropout
        )
        yield last
