"""Reading several runs for :mod:`.multirun`: the closed-loop folder, or input/output pairs.

The SRS2015 closed-loop folder holds ``expt{E}_run{R}_current_mA.csv``, ``_fused_mm.csv``,
``_lqg_yhat_mm.csv`` and (all but one) ``_setpoint_mm.csv``, samples 1/6 s apart (the
repository's plotting script). Row 0 of every run is not the run's: its current is the
previous run's last command (169..178 mA while the next rows are 0..60 mA) and its estimator
output the initial value 2100.846 mm, so ``drop_first`` (default 1) rows are dropped.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from ..errors import ConfigError
from .data import read_column
from .multirun import Run

__all__ = ["CLOSED_LOOP_TS", "load_closed_loop", "load_pairs"]

#: s, the closed-loop runs' sample spacing
CLOSED_LOOP_TS = 1.0 / 6.0


def load_closed_loop(
    folder: str | os.PathLike, *, ts: float = CLOSED_LOOP_TS, drop_first: int = 1
) -> list[Run]:
    """Every ``*_current_mA.csv`` with its ``*_fused_mm.csv`` in ``folder``, sorted by name."""
    d = Path(folder)
    if not d.is_dir():
        raise ConfigError(f"--runs {d}: expected a folder of closed-loop runs, found none")
    runs = []
    for cur in sorted(d.glob("*_current_mA.csv")):
        name = cur.name.removesuffix("_current_mA.csv")
        fused = d / f"{name}_fused_mm.csv"
        if not fused.is_file():
            raise ConfigError(f"--runs {d}: {cur.name} has no {fused.name} beside it")
        u = read_column(cur, what="current")
        y = read_column(fused, what="fused depth")
        n = min(u.size, y.size)
        extra = {}
        for key, suffix in (("setpoint_mm", "_setpoint_mm.csv"), ("yhat_mm", "_lqg_yhat_mm.csv")):
            f = d / f"{name}{suffix}"
            if f.is_file():
                extra[key] = read_column(f, what=key)[drop_first:n]
        runs.append(Run(name, u[drop_first:n], y[drop_first:n], ts, **extra))
    if not runs:
        raise ConfigError(f"--runs {d}: expected *_current_mA.csv + *_fused_mm.csv, found none")
    return runs


def load_pairs(inputs: Sequence[str], outputs: Sequence[str], *, ts: float) -> list[Run]:
    """Runs from repeated ``--input``/``--output`` files (pairwise, in order)."""
    if len(inputs) != len(outputs):
        raise ConfigError(
            f"--input/--output: expected as many inputs as outputs, found "
            f"{len(inputs)} and {len(outputs)}"
        )
    runs = []
    for i, (fi, fo) in enumerate(zip(inputs, outputs, strict=True)):
        u = read_column(fi, what="input")
        y = read_column(fo, what="output")
        n = min(u.size, y.size)
        if abs(u.size - y.size) > 3:
            raise ConfigError(
                f"input {fi} has {u.size} samples, output {fo} has {y.size}: expected the same"
            )
        runs.append(Run(f"run{i}:{Path(fi).stem}", u[:n], y[:n], ts))
    return runs
