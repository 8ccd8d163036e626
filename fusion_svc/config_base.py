"""What every section of the configuration checks against: the sensor names and the checks.

Part of :mod:`fusion_svc.config`, split from it by size (STYLE rule 2); import the
configuration from :mod:`fusion_svc.config`, which re-exports :data:`SENSORS`. This module is
the bottom of the configuration's modules: the sections (:mod:`fusion_svc.config`,
:mod:`fusion_svc.config_tracker`, :mod:`fusion_svc.config_central`) and the loader
(:mod:`fusion_svc.config_load`) import it, it imports none of them. Standard library only,
like the rest of the configuration: every process imports it before anything else.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Any

from .errors import ConfigError

__all__ = ["SENSORS", "check", "check_numbers", "check_slow_taus"]

#: the two cameras, by their frame/pipe name
SENSORS = ("xbox360", "kinect_v2")


def check(cond: bool, key: str, expected: str, found: Any) -> None:
    """Raise :class:`~fusion_svc.errors.ConfigError` unless ``cond``.

    The message is ``config: <key> expected <expected>, found <found!r>``: ``key`` is the
    dotted key (``central.ts_s``), ``expected`` the allowed values in words with their unit.
    """
    if not cond:
        raise ConfigError(f"config: {key} expected {expected}, found {found!r}")


def check_numbers(
    obj: Any, where: str, *, positive: tuple[str, ...] = (), nonnegative: tuple[str, ...] = ()
) -> None:
    """Raise :class:`~fusion_svc.errors.ConfigError` unless each of ``obj``'s attributes named
    in ``positive`` is a finite number > 0 and each in ``nonnegative`` one >= 0. The message
    is ``<where>: <name> expected a number > 0, found <value!r>`` (``>= 0``): for settings
    objects built in code, named by their owner (``refit``), not by a configuration key."""
    for names, word, ok in (
        (positive, "> 0", lambda v: v > 0),
        (nonnegative, ">= 0", lambda v: v >= 0),
    ):
        for name in names:
            v = getattr(obj, name)
            if not (math.isfinite(v) and ok(v)):
                raise ConfigError(f"{where}: {name} expected a number {word}, found {v!r}")


def check_slow_taus(cfg: Any, section: str, var_key: str, tau_key: str) -> None:
    """A per-sensor slow error's time constants (``tau_key``): each a sensor and > 0 s, the
    same sensors as its variances (``var_key``, checked by the caller); both made read-only."""
    var, tau = getattr(cfg, var_key), getattr(cfg, tau_key)
    for k, v in tau.items():
        check(k in SENSORS and v > 0, f"{section}.{tau_key}.{k}", "a sensor and > 0 s", v)
    check(
        set(var) == set(tau),
        f"{section}.{tau_key}",
        f"the sensors of {section}.{var_key} ({sorted(var)})",
        sorted(tau),
    )
    for k in (var_key, tau_key):
        object.__setattr__(cfg, k, MappingProxyType(dict(getattr(cfg, k))))
