"""Write what ``sysid fit`` found: ``table.md``, ``fit.json``, plots, ``model.toml``.

The chosen model is written in the house units of :mod:`fusion_svc.model` (y in metres, u in
mA): the state is scaled with the output (``B`` × s, ``C`` and ``K`` unchanged, noise variance
× s², for data in mm ``s = 10⁻³``), so ``C = [1, 0, …]`` stays as in the published model.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..model import DeadBandSaturation, LinearModel, save_model
from .fit import FitResult, FitRow
from .metrics import score
from .polymodel import PolyModel

__all__ = ["to_linear_model", "write_table", "write_fit", "Y_SCALE_TO_M"]

#: metres per output unit
Y_SCALE_TO_M = {"m": 1.0, "mm": 1e-3}


def to_linear_model(
    model: PolyModel, *, ts: float, y_unit: str, u_offset_mA: float, y_offset: float, source: str
) -> LinearModel:
    """The estimate as a :class:`~fusion_svc.model.LinearModel` (y in m, u in mA).

    For a Hammerstein model the linear part is driven by ``v = f(u)``; ``u_offset_mA`` of the
    result is then the mean of ``v`` (the map's output), and ``f`` is stored with it.
    """
    s = Y_SCALE_TO_M[y_unit]
    A, B, C, K = model.to_ss()
    nl = None
    if model.nonlinearity is not None:
        nl = model.nonlinearity.f  # type: ignore[attr-defined]
        u_offset_mA = model.nonlinearity.v_offset  # type: ignore[attr-defined]
        if not isinstance(nl, DeadBandSaturation):
            nl = None  # a polynomial map: written as extra keys by write_fit
    return LinearModel(
        A=np.array(A, float),
        B=np.array(B, float) * s,
        C=np.array(C, float),
        ts=ts,
        K=np.array(K, float),
        D=0.0,
        noise_var=model.noise_var * s * s,
        u_offset_mA=float(u_offset_mA),
        y_offset_m=float(y_offset) * s,
        source=source,
        input_nonlinearity=nl,
    )


def _fmt(x: float, digits: int = 4) -> str:
    if not np.isfinite(x):
        return "−∞" if x < 0 else "nan"
    return f"{x:.{digits}g}" if abs(x) < 1e-2 else f"{x:.2f}"


def write_table(result: FitResult, *, y_unit: str) -> str:
    """The Markdown table: one row per structure and order, train | test columns."""
    head = (
        f"| structure | order | d | train MSE ({y_unit}²) | train fit 1-step % | "
        f"train fit sim % | train FPE | test MSE | test fit 1-step % | test fit sim % | "
        f"test FPE | stable |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in result.rows:
        t, v = r.train, r.test
        lines.append(
            f"| {r.structure} | {r.order} | {r.model.n_params} | {_fmt(t.mse)} | "
            f"{_fmt(t.fit_1step)} | {_fmt(t.fit_sim)} | {_fmt(t.fpe)} | "
            f"{_fmt(v.mse)} | {_fmt(v.fit_1step)} | {_fmt(v.fit_sim)} | "
            f"{_fmt(v.fpe)} | {'yes' if r.model.is_stable() else 'NO'} |"
        )
    c = result.chosen
    sv = ", ".join(f"{s:.4g}" for s in result.hankel_sv[:10])
    notes = [
        f"Ts = {result.ts} s; estimation on the first {result.n_train} samples "
        f"({result.split:.0%}), test on the other {result.data.u.size - result.n_train}; "
        f"means removed (u: {result.data.u_offset:.4g} mA, y: {result.data.y_offset:.6g} "
        f"{y_unit}).",
        "MSE and FPE are of the one-step prediction errors; FPE = V(1+d/N)/(1−d/N) with "
        "the same formula on each part; fit % = 100(1 − ‖y − ŷ‖/‖y − ȳ‖) (MATLAB).",
        f"Hankel (N4SID) singular values, largest first: {sv}",
        f"Chosen (best test simulation fit among stable models): **{c.structure} order "
        f"{c.order}**, test sim fit {_fmt(c.test.fit_sim)} %.",
    ]
    return head + "\n".join(lines) + "\n\n" + "\n\n".join(notes) + "\n"


def _plot(path: Path, result: FitResult, row: FitRow, *, y_unit: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = result.n_train
    d = result.data
    t = np.arange(d.y.size) * result.ts
    _, yp_e, ys_e = score(row.model, d.u[:k], d.y[:k])
    _, yp_v, ys_v = score(row.model, d.u[k:], d.y[k:])
    fig, axes = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for ax, (name, e, v, fe, fv) in zip(
        axes,
        (
            ("one-step prediction", yp_e, yp_v, row.train.fit_1step, row.test.fit_1step),
            ("simulation", ys_e, ys_v, row.train.fit_sim, row.test.fit_sim),
        ),
        strict=True,
    ):
        ax.plot(t, d.y, color="0.3", lw=0.8, label="measured")
        ax.plot(t[:k], e, color="C0", lw=0.8, label=f"{name}, train (fit {fe:.1f} %)")
        ax.plot(t[k:], v, color="C1", lw=0.8, label=f"{name}, test (fit {fv:.1f} %)")
        ax.axvline(t[k], color="k", ls=":", lw=0.8)
        ax.set_ylabel(f"y − ȳ ({y_unit})")
        ax.legend(loc="upper right", fontsize=8)
        ax.set_title(f"{row.structure} order {row.order}: measured vs {name}", fontsize=10)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_sv(path: Path, sv: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(np.arange(1, sv.size + 1), sv, "o-")
    ax.set_xlabel("state index")
    ax.set_ylabel("singular value")
    ax.set_title("Hankel (N4SID) singular values: the order is where they drop", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_fit(
    out: str | os.PathLike, result: FitResult, *, y_unit: str, source: str, plots: bool = True
) -> dict[str, Path]:
    """Write ``table.md``, ``fit.json``, ``model.toml`` and the plots into ``out``."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    paths = {"table": d / "table.md", "json": d / "fit.json", "model": d / "model.toml"}
    paths["table"].write_text(write_table(result, y_unit=y_unit), encoding="utf-8")
    paths["json"].write_text(json.dumps(result.as_dict(), indent=1) + "\n", encoding="utf-8")
    c = result.chosen
    lm = to_linear_model(
        c.model,
        ts=result.ts,
        y_unit=y_unit,
        u_offset_mA=result.data.u_offset,
        y_offset=result.data.y_offset,
        source=source,
    )
    extra = {
        "structure": c.structure,
        "order": c.order,
        "fit_sim_test_percent": c.test.fit_sim,
        "fit_1step_test_percent": c.test.fit_1step,
    }
    f = getattr(c.model.nonlinearity, "f", None)
    if f is not None and not isinstance(f, DeadBandSaturation):
        # fusion_svc.model reads dead band + saturation maps only: the polynomial map is kept
        # as plain keys (v = center + scale·Σ alpha_i ((u − center)/scale)^i, u_offset_mA is
        # the offset of v); a controller loading this file sees the linear part alone
        extra |= {
            "input_map": "polynomial",
            "input_map_alpha": list(f.alpha),
            "input_map_center_mA": f.center_mA,
            "input_map_scale_mA": f.scale_mA,
            "input_map_range_mA": list(f.range_mA),
        }
    save_model(paths["model"], lm, extra=extra)
    if plots:
        paths["plot_chosen"] = d / f"fit_{c.structure}_n{c.order}.png"
        _plot(paths["plot_chosen"], result, c, y_unit=y_unit)
        for r in result.rows:
            if r.order == min(row.order for row in result.rows) and r is not c:
                p = d / f"fit_{r.structure}_n{r.order}.png"
                _plot(p, result, r, y_unit=y_unit)
                paths[f"plot_{r.structure}_n{r.order}"] = p
        paths["hankel"] = d / "hankel_sv.png"
        _plot_sv(paths["hankel"], result.hankel_sv)
    return paths
