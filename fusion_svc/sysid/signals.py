"""Excitation signals for identification, and their figures of merit.

Every signal is ``mean ± amplitude`` around an operating point (mA), optionally band-limited
(a 4th-order Butterworth low-pass applied forwards and backwards, so no phase shift, to a
signal padded on both sides so that it has no start transient, then rescaled so its peak
deviation is the amplitude again) and finally clipped to the valve's range. Random signals
come from :class:`numpy.random.Generator` with the PCG64 bit generator (period 2¹²⁸; seeded,
so a signal is reproducible from its seed).

- ``uniform``: white noise uniform on ``[mean − A, mean + A]``;
- ``gaussian``: white Gaussian noise, ``mean + std·N(0, 1)``;
- ``prbs``: a maximum-length sequence (MLS) from a linear-feedback shift register of ``register``
  bits (period ``2^register − 1`` bits, :func:`scipy.signal.max_len_seq`), levels ``mean ± A``,
  each bit held ``hold`` samples;
- ``sawtooth``: a ramp from ``mean − A`` to ``mean + A`` every ``period`` samples.

Crest factor (peak over RMS of the deviation from the mean, 1 for a binary signal, √3 for a
uniform one): ``C_r = max|u − ū| / sqrt(mean((u − ū)²))`` — low is good, the signal puts much
power in for its peak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, max_len_seq, sosfiltfilt, welch

from ..errors import ConfigError

__all__ = [
    "KINDS",
    "SignalSpec",
    "design",
    "band_pad",
    "crest_factor",
    "power_spectrum",
    "RNG_NAME",
]

KINDS = ("uniform", "gaussian", "prbs", "sawtooth")
#: the generator random signals use
RNG_NAME = "numpy PCG64 (period 2^128)"


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """What to design. Currents in mA, ``ts`` in s, ``band_hz`` in Hz (None: white)."""

    kind: str
    n: int
    ts: float = 0.048
    mean: float = 100.0
    amplitude: float = 50.0
    std: float | None = None
    seed: int = 0
    register: int = 10
    hold: int = 1
    period: int = 200
    band_hz: float | None = None
    clip: tuple[float, float] = (0.0, 190.0)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"--kind: expected one of {', '.join(KINDS)}, found {self.kind!r}")
        if self.n < 2:
            raise ConfigError(f"--n: expected at least 2 samples, found {self.n}")
        if not self.ts > 0.0:
            raise ConfigError(f"--ts: expected > 0 s, found {self.ts}")
        if self.amplitude < 0.0:
            raise ConfigError(f"--amplitude: expected >= 0 mA, found {self.amplitude}")
        if not 2 <= self.register <= 32:
            raise ConfigError(f"--register: expected 2..32 bits, found {self.register}")
        if self.hold < 1:
            raise ConfigError(f"--hold: expected >= 1 sample, found {self.hold}")
        if self.period < 2:
            raise ConfigError(f"--period: expected >= 2 samples, found {self.period}")
        lo, hi = self.clip
        if not lo < hi:
            raise ConfigError(f"--clip: expected LOW < HIGH, found {lo} {hi}")
        if self.band_hz is not None and not 0.0 < self.band_hz < 0.5 / self.ts:
            raise ConfigError(
                f"--band: expected 0 < Hz < Nyquist {0.5 / self.ts:g}, found {self.band_hz}"
            )


def _raw(spec: SignalSpec, pad: int = 0) -> np.ndarray:
    """The unfiltered signal on samples ``k = −pad … n + pad − 1`` (``pad`` extra on each side).

    Deterministic kinds continue their pattern into the padding (``k`` taken modulo the
    period); random kinds draw ``n + 2·pad`` values, so ``pad = 0`` gives the plain signal.
    """
    rng = np.random.Generator(np.random.PCG64(spec.seed))
    m = spec.n + 2 * pad
    if spec.kind == "uniform":
        return spec.mean + rng.uniform(-spec.amplitude, spec.amplitude, m)
    if spec.kind == "gaussian":
        std = spec.amplitude / 3.0 if spec.std is None else spec.std
        return spec.mean + std * rng.standard_normal(m)
    k = np.arange(-pad, spec.n + pad)
    if spec.kind == "prbs":
        period = 2**spec.register - 1
        seq = max_len_seq(spec.register, length=period)[0].astype(float)
        bits = seq[(k // spec.hold) % period]
        return spec.mean + spec.amplitude * (2.0 * bits - 1.0)
    return spec.mean - spec.amplitude + 2.0 * spec.amplitude * (k % spec.period) / (spec.period - 1)


def band_pad(band_hz: float, ts: float) -> int:
    """Samples of padding on each side that the band-limiting filter needs to forget its start.

    The 4th-order Butterworth low-pass at ``f_c`` has its slowest poles at damping
    ``ζ = sin(π/8)``, so its impulse response decays as ``exp(−ζ·2π f_c t)``; ``t = 12/(ζ·2π f_c)``
    takes it below 1e-5 of its start (e^−12). Without the padding the forward–backward filter's edge
    values are raw, unfiltered samples (odd extension), so the signal would start and end at
    an extreme and the peak rescaling would shrink everything else.
    """
    zeta = float(np.sin(np.pi / 8.0))
    return int(np.ceil(12.0 / (zeta * 2.0 * np.pi * band_hz * ts)))


def design(spec: SignalSpec) -> np.ndarray:
    """The signal ``spec`` describes, mA, length ``spec.n``: raw → band limit → clip.

    Band limiting filters a padded signal (:func:`band_pad` samples each side, dropped after
    filtering), so the signal has no start or end transient; it is then rescaled so its peak
    deviation from ``mean`` is ``amplitude``.
    """
    if spec.band_hz is None:
        return np.clip(_raw(spec), *spec.clip)
    pad = band_pad(spec.band_hz, spec.ts)
    x = _raw(spec, pad)
    sos = butter(4, spec.band_hz, fs=1.0 / spec.ts, output="sos")
    f = sosfiltfilt(sos, x - x.mean(), padtype=None)[pad : pad + spec.n]
    f = f - f.mean()
    peak = float(np.max(np.abs(f)))
    x = spec.mean + (spec.amplitude / peak) * f if peak > 0.0 else np.full(spec.n, spec.mean)
    return np.clip(x, *spec.clip)


def crest_factor(x: np.ndarray) -> float:
    """``max|x − x̄| / rms(x − x̄)``; raises ValueError for a constant signal."""
    d = np.asarray(x, float) - np.mean(x)
    rms = float(np.sqrt(np.mean(d * d)))
    if rms == 0.0:
        raise ValueError("crest_factor: the signal is constant")
    return float(np.max(np.abs(d)) / rms)


def power_spectrum(x: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Welch estimate of the one-sided power spectral density of ``x − x̄``: (Hz, mA²/Hz)."""
    x = np.asarray(x, float)
    return welch(x - x.mean(), fs=1.0 / ts, nperseg=min(1024, x.size))
