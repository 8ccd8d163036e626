"""Synthetic RGB-D cameras of the simulated testbed (Kinect Xbox 360 and Kinect v2).

A :class:`SimCamera` renders one colour + depth pair from the true head pose, so that the real
Haar detector and the real depth extraction run on it:

- **Colour** (BGR ``uint8``): the real face photograph ``assets/face.png`` (a public-domain NASA
  portrait, see ``assets/FACE_SOURCE.md``), scaled to ``w = f_c · W / z`` pixels wide, where
  ``f_c`` is the colour focal length (px), ``W`` = :data:`FACE_WIDTH_MM` the physical width of
  the photograph and ``z`` the true depth (mm), rolled by ``roll_deg`` and shifted sideways by
  ``f_c · lateral_mm / z``, pasted with feathered edges on a static, seeded background.
- **Depth** (``uint16`` mm, 0 = invalid) in the depth camera's own geometry: background (a
  tilted couch plane, with a few invalid "shadow" pixels) and the head ellipse at

  .. math:: D(u, v) = z + δ(t) + n_c + s(u, v) + n_p(u, v)

  with ``δ(t) = δ₀·e^{-t/τ}`` the warm-up drift, ``n_c ~ N(0, σ_c²)`` one common-mode term per
  frame (plus, where ``SimConfig.noise_slow_var_mm2`` names the sensor, a slow Gauss–Markov
  error ``b(t)`` of that variance and time constant ``noise_slow_tau_s``: the real cameras'
  errors stay off for seconds, :mod:`fusion_svc.sysid.camera_noise`; ``b`` is a fixed seeded
  path of the camera's time, held over 1/120 s steps, so rendering stays pure), ``s`` a mild
  face-shape surface (flat over the eyes and face centre, curving back by up to
  :data:`SHAPE_DEPTH_MM` at the rim) and ``n_p ~ N(0, σ_p²)`` small per-pixel noise.
  ``σ_c²`` is chosen so that the median-of-a-window measurement has the configured variance
  ``SimConfig.noise_var_mm2[sensor]``: ``σ_c² = V − σ_b² − (π/2)·σ_p²/N − q²/12`` (``N`` pixels in a
  depth window, ``q`` the local Xbox quantisation step). On the Xbox, depth is quantised through
  the Kinect-360 disparity model (:mod:`fusion_svc.kinect360`). With probability
  ``SimConfig.dropout_prob`` a frame has no valid depth on the head at all.

The colour→depth pixel mapping is explicit and affine, ``(x_d, y_d) = (s_x·x + o_x, s_y·y + o_y)``
(:attr:`CameraModel.colour_to_depth`): identity-like for the Xbox (registered depth), from both
pin-hole models for the v2 (the baseline parallax is ignored: < 2 px at 0.7 m).

:meth:`SimCamera.render` is pure given ``(truth, t, rng)``: no clock, no file, no process, so the
tests and benchmarks use it directly. Everything that does not depend on the frame (background,
scaled faces per size, shape patches) is computed once and cached, and so are the last
:data:`PATCH_CACHE` blended face patches by (size, roll, position): a head that has not moved
costs a copy instead of a float blend, with the same pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from ..config import SENSORS, SensorConfig, SimConfig
from ..errors import ConfigError
from ..kinect360 import mm_to_raw11, raw11_depth_mm, raw11_lut

__all__ = [
    "FACE_WIDTH_MM",
    "SHAPE_DEPTH_MM",
    "CameraModel",
    "camera_model",
    "SimFrame",
    "SimCamera",
    "load_face",
    "PATCH_CACHE",
]

#: physical width of the face photograph (the whole 200-px crop), mm; its Haar face box is
#: about half of it (≈ 140 mm), as on a real adult face
FACE_WIDTH_MM = 280.0
#: how far the face surface curves back from the flat front at the rim of the head ellipse, mm
SHAPE_DEPTH_MM = 30.0
#: per-pixel depth noise σ_p, mm (small: most of the measured variance is per-frame common mode)
PIXEL_SIGMA_MM = {"xbox360": 1.0, "kinect_v2": 0.8}
#: blended face patches a camera keeps, by (size, roll, position) (:meth:`SimCamera.render`)
PATCH_CACHE = 16
#: side of the depth window the noise calibration assumes, px (TrackerConfig.depth_window_px)
_CAL_WINDOW_PX = 5

# Head geometry in the photograph, in units of the crop width (200 px) from its top-left corner:
# ellipse of the head (hair included) and the two eye centres (measured with haarcascade_eye).
_HEAD_C = (108.0 / 200.0, 95.0 / 200.0)
_HEAD_AX = (78.0 / 200.0, 98.0 / 200.0)
_FLAT_R2 = 0.2  # s(u, v) = 0 for r² < 0.2 (eyes at r² ≈ 0.12, face centre ≈ 0): flat front
_FACE_PATH = Path(__file__).parent / "assets" / "face.png"
_RAW11_LUT = raw11_lut()  # raw disparity → whole mm


@dataclass(frozen=True, slots=True)
class CameraModel:
    """Pin-hole geometry of one simulated camera.

    colour_size, depth_size : (width, height) px
    colour_focal_px, depth_focal_px : focal lengths, px
    colour_centre, depth_centre : principal points (x, y), px
    colour_to_depth : (s_x, s_y, o_x, o_y), ``x_d = s_x·x + o_x``, ``y_d = s_y·y + o_y``
    quantise : True for the Kinect-360 disparity quantisation
    """

    sensor: str
    colour_size: tuple[int, int]
    colour_focal_px: float
    colour_centre: tuple[float, float]
    depth_size: tuple[int, int]
    depth_focal_px: float
    depth_centre: tuple[float, float]
    colour_to_depth: tuple[float, float, float, float]
    quantise: bool


def camera_model(sensor: str, sensor_cfg: SensorConfig) -> CameraModel:
    """The camera model of ``sensor`` with the colour image at the configured size.

    Xbox 360: colour 640×480, f = 525 px, depth registered to colour at 640×480 (mapping
    ``(640/w, 480/h, 0, 0)``). Kinect v2: colour 1920×1080, f = 1081.37 px, scaled to the
    configured width; depth 512×424, f = 365.5 px, mapping from the two pin-hole models.
    """
    w, h = sensor_cfg.width, sensor_cfg.height
    if sensor == "xbox360":
        s = w / 640.0
        return CameraModel(
            sensor,
            (w, h),
            525.0 * s,
            ((w - 1) / 2, (h - 1) / 2),
            (640, 480),
            525.0,
            (319.5, 239.5),
            (640.0 / w, 480.0 / h, 0.0, 0.0),
            True,
        )
    if sensor == "kinect_v2":
        s = w / 1920.0
        fc, cc = 1081.37 * s, ((w - 1) / 2, (h - 1) / 2)
        fd, cd = 365.5, (255.5, 211.5)
        k = fd / fc
        return CameraModel(
            sensor,
            (w, h),
            fc,
            cc,
            (512, 424),
            fd,
            cd,
            (k, k, cd[0] - k * cc[0], cd[1] - k * cc[1]),
            False,
        )
    raise ValueError(f"sensor: expected one of {SENSORS}, found {sensor!r}")


@dataclass(frozen=True, slots=True)
class SimFrame:
    """One rendered frame and the truth behind it.

    colour : (H, W, 3) uint8 BGR; depth_mm : (h, w) uint16 mm, 0 = invalid
    truth_mm : true head depth (without drift or noise), mm
    face_box : (x, y, w, h) of the face photograph's Haar face box, colour px (truth)
    eyes : the two true eye centres, colour px
    dropout : True if this frame's head has no valid depth
    """

    colour: np.ndarray
    depth_mm: np.ndarray
    colour_to_depth: tuple[float, float, float, float]
    truth_mm: float
    face_box: tuple[int, int, int, int]
    eyes: tuple[tuple[float, float], tuple[float, float]]
    dropout: bool


@lru_cache(maxsize=1)
def load_face() -> np.ndarray:
    """The face photograph, BGR uint8 (read once)."""
    img = cv2.imread(str(_FACE_PATH), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"sim camera: cannot read the face photograph {_FACE_PATH}")
    img.setflags(write=False)
    return img


# face box and eyes in the crop, units of the crop width (haarcascade_frontalface_alt, _eye)
_FACE_BOX = (58.0 / 200.0, 55.0 / 200.0, 99.0 / 200.0, 99.0 / 200.0)
_EYES = ((82.0 / 200.0, 88.0 / 200.0), (127.0 / 200.0, 91.0 / 200.0))


def _rot(cx: float, cy: float, roll_deg: float):
    a = math.radians(roll_deg)
    c, s = math.cos(a), math.sin(a)
    return lambda x, y: (cx + c * (x - cx) - s * (y - cy), cy + s * (x - cx) + c * (y - cy))


class _SlowPath:
    """A stationary Gauss–Markov path ``b(t)`` (variance ``var`` mm², time constant ``tau``
    s) on a grid of ``step`` s from ``t = 0``: a function of ``t`` (the same ``t`` gives the
    same value whatever was asked before). Drawn in chunks of ``chunk`` steps, chunk ``k`` from
    its own generator ``(seed, k)`` and the end of chunk ``k − 1``; only each chunk's end and
    the chunk last used are kept, so a tracker that runs for hours holds a few kB."""

    def __init__(
        self,
        var: float,
        tau: float,
        seed: tuple[int, ...],
        *,
        step: float = 1 / 120,
        chunk: int = 12000,
    ) -> None:
        self.var, self.phi, self.step, self.chunk = var, math.exp(-step / tau), step, chunk
        self.seed = tuple(seed)
        b0 = math.sqrt(var) * np.random.default_rng(self.seed + (0,)).standard_normal()
        self._ends = [b0]  # b just before chunk k starts, k = 0, 1, …
        self._cached: tuple[int, np.ndarray] | None = None

    def _chunk(self, k: int) -> np.ndarray:
        from scipy.signal import lfilter

        if self._cached is not None and self._cached[0] == k:
            return self._cached[1]
        while len(self._ends) <= k:  # the ends up to chunk k, each from the one before
            self._ends.append(float(self._draw(len(self._ends) - 1, lfilter)[-1]))
        path = self._draw(k, lfilter)
        self._cached = (k, path)
        return path

    def _draw(self, k: int, lfilter) -> np.ndarray:
        rng = np.random.default_rng(self.seed + (k + 1,))
        w = math.sqrt(self.var * (1 - self.phi**2)) * rng.standard_normal(self.chunk)
        return lfilter([1.0], [1.0, -self.phi], w, zi=[self.phi * self._ends[k]])[0]

    def __call__(self, t_s: float) -> float:
        n = max(0, int(t_s / self.step))
        return float(self._chunk(n // self.chunk)[n % self.chunk])


class SimCamera:
    """Renderer of one simulated camera.

    Parameters
    ----------
    sensor : ``xbox360`` | ``kinect_v2``
    sensor_cfg : the sensor's :class:`~fusion_svc.config.SensorConfig` (colour size)
    sim_cfg : :class:`~fusion_svc.config.SimConfig` (noise variance, dropouts, drift, seed)
    """

    def __init__(self, sensor: str, sensor_cfg: SensorConfig, sim_cfg: SimConfig) -> None:
        self.model = camera_model(sensor, sensor_cfg)
        self.sensor = sensor
        self.sim = sim_cfg
        self.noise_var_mm2 = float(sim_cfg.noise_var_mm2.get(sensor, 0.0))
        self.pixel_sigma_mm = PIXEL_SIGMA_MM[sensor]
        seed = np.random.default_rng([sim_cfg.seed, 1000 + SENSORS.index(sensor)])
        self._bg_colour = _background_colour(self.model.colour_size, seed)
        self._bg_depth = [
            _background_depth(self.model.depth_size, sim_cfg.rest_mm, seed, self.model.quantise)
            for _ in range(4)
        ]
        self._face_cache: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = {}
        self._patch_cache: dict[tuple[int, float, int, int], tuple[tuple, np.ndarray] | None] = {}
        self._shape_cache: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = {}
        self.slow_var_mm2 = float(sim_cfg.noise_slow_var_mm2.get(sensor, 0.0))
        self._slow = (
            None
            if self.slow_var_mm2 <= 0
            else _SlowPath(
                self.slow_var_mm2,
                sim_cfg.noise_slow_tau_s[sensor],
                (sim_cfg.seed, 2000 + SENSORS.index(sensor)),
            )
        )
        if self._slow is not None and self.common_var_mm2(sim_cfg.rest_mm) <= 0:
            raise ConfigError(
                f"sim.noise_slow_var_mm2.{sensor}: expected less than the part of "
                f"sim.noise_var_mm2.{sensor} ({self.noise_var_mm2:g} mm²) left after the "
                f"per-pixel noise and quantisation, found {self.slow_var_mm2:g}"
            )

    def rng(self) -> np.random.Generator:
        """The camera's noise generator, seeded by ``(SimConfig.seed, sensor index)``."""
        return np.random.default_rng([self.sim.seed, SENSORS.index(self.sensor)])

    def common_var_mm2(self, depth_mm: float) -> float:
        """σ_c², mm², so that the window-median measurement has variance ``noise_var_mm2``."""
        n = _CAL_WINDOW_PX * _CAL_WINDOW_PX
        v = self.noise_var_mm2 - self.slow_var_mm2 - (math.pi / 2) * self.pixel_sigma_mm**2 / n
        if self.model.quantise:
            r = mm_to_raw11(depth_mm)
            q = float(raw11_depth_mm(r - 1) - raw11_depth_mm(r))
            v -= q * q / 12.0
        return max(v, 0.0)

    # ------------------------------------------------------------ rendering

    def render(
        self,
        truth_mm: float,
        t_s: float,
        rng: np.random.Generator,
        *,
        lateral_mm: float = 0.0,
        roll_deg: float = 0.0,
    ) -> SimFrame:
        """Render one frame.

        Parameters
        ----------
        truth_mm : true head depth, mm (along this camera's optical axis)
        t_s : time since the camera started, s (drives the warm-up drift)
        rng : noise generator (e.g. :meth:`rng`)
        lateral_mm : sideways head offset, mm (+ = image right)
        roll_deg : head roll, degrees (+ = clockwise in the image)
        """
        if not (math.isfinite(truth_mm) and 100.0 <= truth_mm <= 5000.0):
            raise ValueError(f"truth_mm: expected 100..5000 mm, found {truth_mm!r}")
        m = self.model
        roll = round(float(roll_deg) * 2.0) / 2.0  # 0.5° steps keep the caches small
        # colour
        wc = max(8, int(round(m.colour_focal_px * FACE_WIDTH_MM / truth_mm)))
        face, alpha = self._scaled_face(wc, roll)
        cx = m.colour_centre[0] + m.colour_focal_px * lateral_mm / truth_mm
        cy = m.colour_centre[1]
        x0, y0 = int(round(cx - wc / 2)), int(round(cy - face.shape[0] / 2))
        colour = self._bg_colour.copy()
        self._paste_face(colour, face, alpha, (wc, roll, x0, y0))
        rot = _rot(x0 + wc / 2, y0 + face.shape[0] / 2, roll)
        eyes = tuple(rot(x0 + ex * wc, y0 + ey * wc) for ex, ey in _EYES)
        fb = _FACE_BOX
        fcx, fcy = rot(x0 + (fb[0] + fb[2] / 2) * wc, y0 + (fb[1] + fb[3] / 2) * wc)
        fw = fb[2] * wc
        face_box = (
            int(round(fcx - fw / 2)),
            int(round(fcy - fw / 2)),
            int(round(fw)),
            int(round(fw)),
        )
        # depth
        depth = self._bg_depth[int(rng.integers(len(self._bg_depth)))].copy()
        dropout = bool(rng.random() < self.sim.dropout_prob)
        sx, sy, ox, oy = m.colour_to_depth
        wd = max(8, int(round(m.depth_focal_px * FACE_WIDTH_MM / truth_mm)))
        shape, mask = self._shape(wd, roll)
        dcx, dcy = sx * cx + ox, sy * cy + oy
        # the face photograph's centre maps to dcx, dcy; its height scales with its width
        xd0 = int(round(dcx - wd / 2))
        yd0 = int(round(dcy - shape.shape[0] / 2))
        drift = self.sim.warmup_drift_mm * math.exp(-max(t_s, 0.0) / self.sim.warmup_tau_s)
        z = truth_mm + drift + rng.normal(0.0, math.sqrt(self.common_var_mm2(truth_mm)))
        if self._slow is not None:
            z += self._slow(t_s)
        _paste_depth(
            depth,
            shape,
            mask,
            xd0,
            yd0,
            z,
            self.pixel_sigma_mm,
            rng,
            quantise=m.quantise,
            dropout=dropout,
        )
        return SimFrame(colour, depth, m.colour_to_depth, float(truth_mm), face_box, eyes, dropout)  # type: ignore[arg-type]

    def _paste_face(
        self,
        colour: np.ndarray,
        face: np.ndarray,
        alpha: np.ndarray,
        key: tuple[int, float, int, int],
    ) -> None:
        """Blend the scaled ``face`` into ``colour`` (a copy of the background) at ``key``'s
        ``(x0, y0)``. The blended patch depends only on ``key = (width, roll, x0, y0)`` (the
        background is fixed), so the last :data:`PATCH_CACHE` patches are kept: a head that
        stays where it was (most frames of a session) costs a copy, not a float blend; the
        pixels are the same either way."""
        hit = self._patch_cache.get(key, False)
        if hit is False:
            hit = _blended_patch(self._bg_colour, face, alpha, key[2], key[3])
            if len(self._patch_cache) >= PATCH_CACHE:
                del self._patch_cache[next(iter(self._patch_cache))]  # the oldest entry
            self._patch_cache[key] = hit
        if hit is not None:
            d, patch = hit
            colour[d] = patch

    def _scaled_face(self, width: int, roll: float) -> tuple[np.ndarray, np.ndarray]:
        key = (width, roll)
        hit = self._face_cache.get(key)
        if hit is None:
            src = load_face()
            height = int(round(width * src.shape[0] / src.shape[1]))
            face = cv2.resize(src, (width, height), interpolation=cv2.INTER_AREA)
            alpha = _feather(width, height)
            if roll:
                rm = cv2.getRotationMatrix2D((width / 2, height / 2), -roll, 1.0)
                face = cv2.warpAffine(
                    face,
                    rm,
                    (width, height),
                    flags=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE,
                )
                alpha = cv2.warpAffine(alpha, rm, (width, height), flags=cv2.INTER_LINEAR)
            hit = (face, alpha[..., None])
            if len(self._face_cache) > 256:
                self._face_cache.clear()
            self._face_cache[key] = hit
        return hit

    def _shape(self, width: int, roll: float) -> tuple[np.ndarray, np.ndarray]:
        key = (width, roll)
        hit = self._shape_cache.get(key)
        if hit is None:
            src = load_face()
            height = int(round(width * src.shape[0] / src.shape[1]))
            u = (np.arange(width, dtype=np.float32) + 0.5) / width
            v = (np.arange(height, dtype=np.float32) + 0.5) / width
            r2 = ((u[None, :] - _HEAD_C[0]) / _HEAD_AX[0]) ** 2 + (
                (v[:, None] - _HEAD_C[1]) / _HEAD_AX[1]
            ) ** 2
            shape = SHAPE_DEPTH_MM * np.clip((r2 - _FLAT_R2) / (1.0 - _FLAT_R2), 0.0, None)
            mask = (r2 <= 1.0).astype(np.uint8)
            if roll:
                rm = cv2.getRotationMatrix2D((width / 2, height / 2), -roll, 1.0)
                shape = cv2.warpAffine(shape, rm, (width, height), flags=cv2.INTER_LINEAR)
                mask = cv2.warpAffine(mask, rm, (width, height), flags=cv2.INTER_NEAREST)
            hit = (shape.astype(np.float32), mask.astype(bool))
            if len(self._shape_cache) > 256:
                self._shape_cache.clear()
            self._shape_cache[key] = hit
        return hit


# ---------------------------------------------------------------- helpers (pure)


def _feather(w: int, h: int, edge_frac: float = 0.06) -> np.ndarray:
    """Alpha (float32, 0..1) of a rectangle with linear ramps on its borders."""
    e = max(1.0, edge_frac * w)
    ax = np.clip(np.minimum(np.arange(w) + 0.5, w - np.arange(w) - 0.5) / e, 0, 1)
    ay = np.clip(np.minimum(np.arange(h) + 0.5, h - np.arange(h) - 0.5) / e, 0, 1)
    return (ay[:, None] * ax[None, :]).astype(np.float32)


def _clip_rect(x0: int, y0: int, w: int, h: int, W: int, H: int):
    """Destination and source slices of a w×h patch at (x0, y0) clipped to a W×H image."""
    dx0, dy0, dx1, dy1 = max(x0, 0), max(y0, 0), min(x0 + w, W), min(y0 + h, H)
    if dx0 >= dx1 or dy0 >= dy1:
        return None
    return (
        (slice(dy0, dy1), slice(dx0, dx1)),
        (slice(dy0 - y0, dy1 - y0), slice(dx0 - x0, dx1 - x0)),
    )


def _blended_patch(
    bg_img: np.ndarray, face: np.ndarray, alpha: np.ndarray, x0: int, y0: int
) -> tuple[tuple[slice, slice], np.ndarray] | None:
    """(destination slices, blended uint8 patch) of ``face`` over ``bg_img`` at (x0, y0),
    ``round(bg + α·(face − bg))``; None when the face lies outside the image."""
    r = _clip_rect(x0, y0, face.shape[1], face.shape[0], bg_img.shape[1], bg_img.shape[0])
    if r is None:
        return None
    d, s = r
    bg = bg_img[d].astype(np.float32)
    a = alpha[s]
    return d, (bg + a * (face[s].astype(np.float32) - bg) + 0.5).astype(np.uint8)


def _paste_depth(
    depth: np.ndarray,
    shape: np.ndarray,
    mask: np.ndarray,
    x0: int,
    y0: int,
    z_mm: float,
    sigma_mm: float,
    rng: np.random.Generator,
    *,
    quantise: bool,
    dropout: bool,
) -> None:
    r = _clip_rect(x0, y0, shape.shape[1], shape.shape[0], depth.shape[1], depth.shape[0])
    if r is None:
        return
    d, s = r
    m = mask[s]
    region = depth[d]
    if dropout:
        region[m] = 0
        return
    vals = shape[s][m] + np.float32(z_mm)
    vals += rng.standard_normal(vals.shape[0], dtype=np.float32) * np.float32(sigma_mm)
    if quantise:  # round(raw11_depth_mm(raw)) is the table's entry: the same values, cheaper
        region[m] = _RAW11_LUT[mm_to_raw11(vals)]
        return
    region[m] = np.clip(np.rint(vals), 0, 65535).astype(np.uint16)


def _background_colour(size: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """A treatment-room-like background: a cool grey wall with a soft vertical gradient, a
    lighter couch band at the bottom and low-frequency texture. BGR uint8, read-only."""
    w, h = size
    y = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None, None]
    wall = np.array([150, 140, 128], np.float32) * (1.05 - 0.25 * y)
    img = np.broadcast_to(wall, (h, w, 3)).copy()
    couch = slice(int(0.82 * h), h)
    img[couch] = np.array([200, 205, 210], np.float32) * (1.0 - 0.1 * y[couch])
    tex = rng.normal(0.0, 1.0, (max(2, h // 24), max(2, w // 24))).astype(np.float32)
    tex = cv2.resize(tex, (w, h), interpolation=cv2.INTER_CUBIC)
    img += 6.0 * tex[..., None]
    out = np.clip(img, 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


def _background_depth(
    size: tuple[int, int], rest_mm: float, rng: np.random.Generator, quantise: bool
) -> np.ndarray:
    """Couch plane tilted from ``rest + 250`` (top) to ``rest + 150`` mm (bottom), per-pixel
    noise σ = 2 mm, ~0.5 % invalid pixels (IR shadows). uint16 mm, read-only."""
    w, h = size
    plane = rest_mm + 250.0 - 100.0 * np.linspace(0, 1, h, dtype=np.float32)[:, None]
    d = plane + rng.normal(0.0, 2.0, (h, w)).astype(np.float32)
    if quantise:
        d = raw11_depth_mm(mm_to_raw11(d))
    out = np.rint(d).astype(np.uint16)
    out[rng.random((h, w)) < 0.005] = 0
    out.setflags(write=False)
    return out
