"""The simulated plants the control bench closes its loop on: the nominal one and its variants.

Each variant is a :class:`~fusion_svc.sim.plant.BladderPlant` built with its own parameters;
the controller keeps its own model (the published one), so a variant is a plant the controller
does not know. All hold the head at ``rest_mm`` = 700 mm with ``rest_current_mA`` = 100 mA, the
controller's operating point, so a variant is wrong about the *incremental* behaviour only.

``nominal``
    the published model with a linear valve (no dead band; saturation at 190 mA, the drivers'
    limit too). :class:`BladderPlant`'s default valve has the 60 mA inlet dead band, so the
    nominal plant is not the default one.
``deadband``
    the default valve: no inlet flow below 60 mA.
``gain_x0.3``, ``gain_x3``
    ``B`` scaled (same poles). The zero-flow depth ``d₀ = rest_mm + |g|·100 mA`` moves with
    the gain ``g``; the travel is ``max(80 mm, 80·g mm)``: the nominal 80 mm is the saturated
    inlet's reach (0.42 mm/mA · 190 mA ≈ 80 mm), kept as long as the larger gain's reach.
``slow_x2``
    twice the time constant, same DC gain: the published model is converted to continuous
    time under a zero-order hold (:func:`to_continuous`: ``[[A_c, B_c], [0, 0]] =
    log([[A, B], [0, 1]]) / Ts``), ``A_c`` and ``B_c`` are halved, and the result is sampled
    again at ``Ts`` (:func:`to_discrete`, :func:`scipy.signal.cont2discrete`).
``testbed_fitted``
    the plant fitted to the real testbed's closed-loop runs (``config/sim-testbed.toml``: its
    model file, valve, rest point and travel; :func:`testbed_config`), positive gain
    (``docs/testbed-model.md``). Unlike the others it rests at its own operating point
    (690 mm at 150 mA), which that file gives central too.
``leak``
    a constant deflating flow ``ℓ`` (``BladderPlant(leak_mA=ℓ)``) from the start. The
    published model has no integrator (with both valves closed the head sinks to ``d₀`` by
    itself, at the plant's own speed), so a constant flow gives no constant sink rate: ``ℓ``
    is sized (:func:`leak_for_sink_rate`) so that the sinking it causes on its own — the
    response of the linear model to a step of ``−ℓ``, whatever the valves do, by
    superposition — peaks at ``LEAK_SINK_MM_S`` = 0.2 mm/s. It settles ``|dc gain|·ℓ`` deeper.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..config import Config, load_config
from ..model import PUBLISHED, LinearModel, slowed, to_continuous, to_discrete
from ..sim.plant import BladderPlant, Valve, plant_from_config

__all__ = [
    "PLANTS",
    "LEAK_SINK_MM_S",
    "NOMINAL_TRAVEL_MM",
    "LINEAR_VALVE",
    "to_continuous",
    "to_discrete",
    "slowed",
    "gain_scaled",
    "step_response_mm",
    "time_constant_s",
    "peak_sink_rate_mm_s",
    "leak_for_sink_rate",
    "make_plant",
    "describe_plant",
    "SIM_TESTBED",
    "testbed_config",
    "reachable",
]

#: the plant variants :func:`make_plant` builds
PLANTS = ("nominal", "deadband", "gain_x0.3", "gain_x3", "slow_x2", "leak", "testbed_fitted")
#: the fitted testbed's profile (``testbed_fitted``)
SIM_TESTBED = Path(__file__).resolve().parents[2] / "config" / "sim-testbed.toml"
#: the leak's peak open-loop sink rate, mm/s
LEAK_SINK_MM_S = 0.2
#: the default plant's bladder travel, mm
NOMINAL_TRAVEL_MM = 80.0
#: the inlet valve without its dead band (saturation as the default valve's)
LINEAR_VALVE = Valve(dead_band_mA=0.0)


def gain_scaled(model: LinearModel, gain: float) -> LinearModel:
    """``model`` with ``B`` times ``gain``: the same poles, ``gain`` times the DC gain."""
    return LinearModel(
        A=model.A,
        B=gain * model.B,
        C=model.C,
        ts=model.ts,
        D=gain * model.D,
        source=f"B x {gain:g}: {model.source}",
    )


def step_response_mm(model: LinearModel, n: int, *, u_mA: float = 1.0) -> np.ndarray:
    """``y`` (mm) of ``model`` from the zero state under a constant input ``u_mA`` applied from
    sample 0: ``n + 1`` samples, ``y[0] = 0``."""
    x = np.zeros(model.A.shape[0])
    y = [0.0]
    for _ in range(n):
        x = model.A @ x + model.B[:, 0] * u_mA
        y.append(1000.0 * float((model.C @ x).item()) + 1000.0 * model.D * u_mA)
    return np.array(y)


def time_constant_s(model: LinearModel) -> float:
    """The slowest pole's time constant, s: ``−Ts / ln max|z|``."""
    return -model.ts / math.log(float(np.max(np.abs(model.poles()))))


def peak_sink_rate_mm_s(model: LinearModel, leak_mA: float) -> float:
    """The fastest the head sinks (mm/s, > 0) under a constant deflating flow ``leak_mA`` on its
    own: the largest rise per period of :func:`step_response_mm` to ``−leak_mA``, over twenty
    time constants."""
    n = int(20 * time_constant_s(model) / model.ts) + 2
    y = step_response_mm(model, n, u_mA=-leak_mA)
    return float(np.max(np.diff(y)) / model.ts)


def leak_for_sink_rate(model: LinearModel, sink_mm_s: float = LEAK_SINK_MM_S) -> float:
    """The leak (flow-equivalent mA) whose :func:`peak_sink_rate_mm_s` is ``sink_mm_s``
    (linear in the leak)."""
    return sink_mm_s / peak_sink_rate_mm_s(model, 1.0)


def _gain_plant(g: float) -> BladderPlant:
    return BladderPlant(
        model=gain_scaled(PUBLISHED, g),
        valve=LINEAR_VALVE,
        travel_mm=max(NOMINAL_TRAVEL_MM, g * NOMINAL_TRAVEL_MM),
    )


def make_plant(name: str) -> BladderPlant:
    """The plant variant ``name`` (one of :data:`PLANTS`; module docstring). Raises
    ValueError for another name."""
    if name == "nominal":
        return BladderPlant(valve=LINEAR_VALVE)
    if name == "deadband":
        return BladderPlant()
    if name == "gain_x0.3":
        return _gain_plant(0.3)
    if name == "gain_x3":
        return _gain_plant(3.0)
    if name == "slow_x2":
        return BladderPlant(model=slowed(PUBLISHED, 2.0), valve=LINEAR_VALVE)
    if name == "leak":
        return BladderPlant(valve=LINEAR_VALVE, leak_mA=leak_for_sink_rate(PUBLISHED))
    if name == "testbed_fitted":
        return plant_from_config(testbed_config().sim)
    raise ValueError(f"plant: expected one of {', '.join(PLANTS)}, found {name!r}")


def describe_plant(plant: BladderPlant) -> dict[str, float]:
    """A plant's parameters as plain numbers (for the bench's JSON)."""
    lo, hi = plant.limits_mm
    return {
        "dc_gain_mm_per_mA": 1000.0 * plant.model.dc_gain_m_per_mA,
        "time_constant_s": time_constant_s(plant.model),
        "dead_band_mA": plant.valve.dead_band_mA,
        "saturation_mA": plant.valve.saturation_mA,
        "leak_mA": plant.leak_mA,
        "rest_mm": plant.rest_mm,
        "rest_current_mA": plant.rest_current_mA,
        "zero_flow_mm": plant.zero_flow_mm,
        "travel_mm": [lo, hi],
    }


def testbed_config(path: Path = SIM_TESTBED, *, matched: bool = False) -> Config:
    """``config/sim-testbed.toml`` with its model's path made absolute (it is relative to the
    checkout); ``matched``: central designs on that model too (``central.model``), else on its
    own (the published one, the default controller's)."""
    cfg = load_config(path)
    model = cfg.sim.model
    if model and not Path(model).is_absolute():
        model = str(path.resolve().parents[1] / model)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, model=model))
    if matched:
        cfg = dataclasses.replace(cfg, central=dataclasses.replace(cfg.central, model=model))
    return cfg


def reachable(
    plant: BladderPlant,
    offset_mm: float,
    *,
    u_limits_mA: tuple[float, float],
    ts: float,
    band_mm: float,
) -> dict[str, object]:
    """What ``plant`` allows for holding its head ``offset_mm`` from its rest depth (negative:
    toward the camera), with the drivers' limits ``u_limits_mA`` = (outlet, inlet), mA.

    Returns ``target_mm``; ``steady_flow_mA``, the flow-equivalent current that holds the head
    there (``(target − d₀)/g`` plus the leak; the command itself on a linear valve);
    ``flow_range_mA``, what the valves can give (``valve.effective`` of the limits: saturation
    and driver); ``headroom_mA``, how far the steady flow is inside that range (< 0: beyond
    it); ``reachable``, inside the travel and the range; ``earliest_in_band_s``, the earliest
    (period ``ts``, s) a full command toward the target from rest brings the head within
    ``band_mm`` of it (None: not within 60 s), a bound no controller within the limits beats."""
    g = 1000.0 * plant.model.dc_gain_m_per_mA
    target = plant.rest_mm + offset_mm
    need = (target - plant.zero_flow_mm) / g + plant.leak_mA
    u_out, u_in = u_limits_mA
    lo_f, hi_f = plant.valve.effective(-u_out), plant.valve.effective(u_in)
    headroom = min(hi_f - need, need - lo_f)
    lo, hi = plant.limits_mm
    rest_flow = plant.valve.effective(plant.rest_current_mA)
    full = u_in if need > rest_flow else (-u_out if need < rest_flow else plant.rest_current_mA)
    s, earliest = plant.rest_state(), None
    for k in range(int(60.0 / ts)):
        if abs(s.depth_mm - target) <= band_mm:
            earliest = round(k * ts, 3)
            break
        s = plant.step(s, full)
    return {
        "target_mm": round(target, 4),
        "steady_flow_mA": round(need, 3),
        "flow_range_mA": [lo_f, hi_f],
        "headroom_mA": round(headroom, 3),
        "reachable": bool(lo <= target <= hi and headroom >= 0),
        "earliest_in_band_s": earliest,
    }
