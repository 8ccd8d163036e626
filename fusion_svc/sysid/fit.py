"""The identification table: every structure × order, scored on estimation and test data.

Procedure (pure; no files): detrend the whole record (means, or lines), split it at
``round(split · N)``, estimate each structure and order on the first part, score it on both
parts (:func:`fusion_svc.sysid.metrics.score`), and choose one model: the stable model with the
best test-data *simulation* fit (ties: the lower order), since a controller relies on
multi-step behaviour, not on the one-step predictor.

Structures: ``ss`` (N4SID refined by PEM, innovations form), ``armax`` (PEM), ``arx`` (least
squares), ``hammerstein`` (dead band + saturation valve map + ARMAX), ``hammerstein-poly``
(polynomial valve map + ARMAX), ``n4sid`` (the raw subspace estimate).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..errors import ConfigError
from .armax import armax
from .arx import arx
from .data import Detrended, detrend, split_index
from .hammerstein import hammerstein
from .metrics import Scores, score
from .polymap import hammerstein_poly
from .polymodel import PolyModel
from .ss import hankel_singular_values, n4sid, ss_pem, subspace_data

__all__ = ["STRUCTURES", "FitRow", "FitResult", "fit_table"]

log = logging.getLogger(__name__)

#: structure names accepted by ``--structure``, in table order
STRUCTURES = ("ss", "armax", "arx", "hammerstein", "hammerstein-poly", "n4sid")


@dataclass(frozen=True, slots=True)
class FitRow:
    """One structure and order: the model and its scores on estimation and test data."""

    structure: str
    order: int
    model: PolyModel
    train: Scores
    test: Scores
    seconds: float

    def as_dict(self) -> dict:
        return {
            "structure": self.structure,
            "order": self.order,
            "train": self.train.as_dict(),
            "test": self.test.as_dict(),
        }


@dataclass(frozen=True, slots=True)
class FitResult:
    """The whole table. ``data`` are the detrended signals; ``n_train`` the split index."""

    ts: float
    split: float
    rows: tuple[FitRow, ...]
    hankel_sv: np.ndarray
    chosen: FitRow
    data: Detrended
    n_train: int
    u_raw: np.ndarray = field(repr=False)

    def as_dict(self) -> dict:
        """The ``fit.json`` shape of issue #5."""
        return {
            "ts": self.ts,
            "split": self.split,
            "models": [r.as_dict() for r in self.rows],
            "hankel_sv": [float(s) for s in self.hankel_sv],
            "chosen": {"structure": self.chosen.structure, "order": self.chosen.order},
        }


def _choose(rows: Sequence[FitRow]) -> FitRow:
    stable = [r for r in rows if r.model.is_stable() and np.isfinite(r.test.fit_sim)]
    pool = stable or list(rows)
    return max(pool, key=lambda r: (round(r.test.fit_sim, 6), -r.order))


def fit_table(
    u: np.ndarray,
    y: np.ndarray,
    *,
    ts: float,
    orders: Sequence[int],
    split: float = 0.6,
    structures: Sequence[str] = STRUCTURES[:3],
    detrend_kind: str = "constant",
    horizon: int | None = None,
    poly_degree: int = 3,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Estimate and score every ``structure`` × ``order``.

    Parameters
    ----------
    u, y : raw input (mA) and output (data units, e.g. mm), same length
    ts : s, sample period (recorded, not used by the estimators)
    orders : model orders (each ≥ 1)
    split : fraction of samples used for estimation (the rest is test data)
    structures : subset of :data:`STRUCTURES`
    detrend_kind : ``'constant'`` or ``'linear'``
    horizon : N4SID block rows (default ``max(15, 2·max(orders))``)
    poly_degree : degree of the ``hammerstein-poly`` input map
    progress : called with one line per finished model
    """
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if u.size != y.size:
        raise ConfigError(
            f"input and output: expected the same number of samples, found {u.size} and {y.size}"
        )
    bad = [s for s in structures if s not in STRUCTURES]
    if bad:
        raise ConfigError(f"--structure: expected some of {', '.join(STRUCTURES)}, found {bad}")
    if not orders or any(int(n) < 1 for n in orders):
        raise ConfigError(f"--orders: expected integers >= 1, found {list(orders)}")
    if not ts > 0.0:
        raise ConfigError(f"--ts: expected a sample period > 0 s, found {ts!r}")
    d = detrend(u, y, kind=detrend_kind)
    k = split_index(u.size, split)
    ue, ye, uv, yv = d.u[:k], d.y[:k], d.u[k:], d.y[k:]
    say = progress or (lambda line: log.info("%s", line))
    i = horizon or max(15, 2 * max(orders))
    sub = subspace_data(ue, ye, horizon=i)
    rows: list[FitRow] = []
    total = len(structures) * len(orders)
    for structure in structures:
        for n in orders:
            t0 = time.perf_counter()
            if structure == "arx":
                model = arx(ue, ye, n)
            elif structure == "armax":
                model = armax(ue, ye, n)
            elif structure == "ss":
                model = ss_pem(sub, n)
            elif structure == "n4sid":
                model = n4sid(sub, n)
            elif structure == "hammerstein-poly":
                model = hammerstein_poly(ue, ye, n, u_offset=d.u_offset, degree=poly_degree)
            else:
                model = hammerstein(ue, ye, n, u_offset=d.u_offset)
            train, *_ = score(model, ue, ye)
            test, *_ = score(model, uv, yv)
            row = FitRow(structure, n, model, train, test, time.perf_counter() - t0)
            rows.append(row)
            say(
                f"[{len(rows)}/{total}] {structure:<11} n={n}: test fit 1-step "
                f"{test.fit_1step:6.2f} %, sim {test.fit_sim:7.2f} % ({row.seconds:.2f} s)"
            )
    return FitResult(
        ts=float(ts),
        split=float(split),
        rows=tuple(rows),
        hankel_sv=hankel_singular_values(sub),
        chosen=_choose(rows),
        data=d,
        n_train=k,
        u_raw=u,
    )
