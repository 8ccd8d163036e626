"""A recording as tables, one per pipe: CSV files, a MATLAB ``.mat`` file, Parquet files.

The columns of a pipe's table are fixed by its frame type's schema (the frame dataclasses of
:mod:`fusion_svc.wire`, and :class:`fusion_svc.sim.world.WorldState` for the ``world`` records
of the simulated truth), never by what the first frame happened to hold: a ``track`` frame
whose ``K`` is null leaves ``K[0]`` and ``K[1]`` empty in its row. A tuple field is one column
per element (``x[0]``, ``x[1]``, ``P[0][1]``); an optional one (``X | None``) is empty (CSV),
NaN (MATLAB) or null (Parquet) when null. Every table starts with ``t_rx`` (monotonic s, when
the recorder saw the record); every time column (``t_rx``, ``t_send``, ``t_capture``, the
world's ``t``; monotonic s) is followed by its companion ``<name>_s``: the same time in
seconds from the recording's start (its first record's ``t_rx``).

Records this module has no schema for (a pipe whose frame ``type`` it does not know, the
free-form ``status`` samples, a record without a map) are skipped and counted in
:attr:`Tables.skipped`, never a crash. Unknown keys in a known frame are ignored, as the
frame's readers do.

MATLAB: ``scipy.io.savemat`` (format 5, which MATLAB and Octave read without HDF5), one
struct per pipe named as the pipe with non-identifier characters as ``_``
(``track.xbox360`` → ``track_xbox360``), fields named as the CSV columns with ``[i]`` as
``_i`` and ``.`` as ``_`` (MATLAB field names cannot hold brackets: ``P[0][1]`` → ``P_0_1``),
each an N×1 column; numbers as double (int64 for an integer column with no null), booleans as
logical, strings as a cell array of char arrays (cellstr). A struct ``recording`` holds the
source file's name and the recording's start ``t0`` (monotonic s).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import wire
from .errors import ConfigError
from .recording import read_recording
from .sim.world import WorldState

__all__ = [
    "Column",
    "Table",
    "Tables",
    "frame_columns",
    "schemas",
    "tables_from_records",
    "mat_name",
    "write_csv",
    "write_mat",
    "write_parquet",
    "add_arguments",
    "run",
]

log = logging.getLogger(__name__)

#: the record kind of the simulated truth (not a frame: no ``type`` key)
WORLD = "world"


@dataclass(frozen=True, slots=True)
class Column:
    """One column: ``name`` as in the CSV header, ``kind`` (``float`` | ``int`` | ``bool`` |
    ``str``), ``path`` (keys and list indices into the frame's map; () for ``t_rx``), ``time``
    (a monotonic time, s) and ``rel`` (the ``_s`` companion of a time column)."""

    name: str
    kind: str
    path: tuple[str | int, ...]
    time: bool = False
    rel: bool = False


def _expand(name: str, tp: Any, path: tuple, out: list[Column]) -> None:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        _expand(name, args[0] if len(args) == 1 else str, path, out)
    elif origin is tuple:
        for i, a in enumerate(typing.get_args(tp)):
            _expand(f"{name}[{i}]", a, path + (i,), out)
    else:
        kind = {float: "float", int: "int", bool: "bool"}.get(tp, "str")
        is_time = kind == "float" and (name == "t" or name.startswith("t_"))
        out.append(Column(name, kind, path, time=is_time))
        if is_time:
            out.append(Column(f"{name}_s", "float", path, time=False, rel=True))


def frame_columns(cls: type) -> list[Column]:
    """The columns of a frame dataclass (``v`` and ``type`` first for a wire frame), after
    ``t_rx`` and its companion ``t_rx_s``."""
    hints = typing.get_type_hints(cls)
    cols = [Column("t_rx", "float", (), time=True), Column("t_rx_s", "float", (), rel=True)]
    names = [f.name for f in dataclasses.fields(cls)]
    if "type" in names:  # a wire frame: its common keys as on the wire
        cols += [Column("v", "int", ("v",)), Column("type", "str", ("type",))]
    for n in names:
        if n != "type":
            _expand(n, hints[n], (n,), cols)
    return cols


def schemas() -> dict[str, list[Column]]:
    """Columns by frame ``type`` (every frame class of :data:`fusion_svc.wire.Frame`, so a new
    frame type is exported as soon as it is there) and ``world``."""
    out = {}
    for cls in typing.get_args(wire.Frame):
        kind = next(f.default for f in dataclasses.fields(cls) if f.name == "type")
        out[kind] = frame_columns(cls)
    out[WORLD] = frame_columns(WorldState)
    return out


@dataclass(slots=True)
class Table:
    """One pipe's rows, column-major: ``data[name]`` lists each row's value (None: null)."""

    pipe: str
    kind: str
    columns: list[Column]
    data: dict[str, list[Any]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.data["t_rx"]) if self.data else 0


@dataclass(slots=True)
class Tables:
    """Every exportable pipe's table, the recording's start ``t0`` (monotonic s), and what was
    skipped (``{reason: count}``)."""

    tables: dict[str, Table]
    t0: float
    skipped: dict[str, int]


def _get(m: Any, path: tuple) -> Any:
    for k in path:
        if isinstance(k, int):
            if not isinstance(m, (list, tuple)) or k >= len(m):
                return None
            m = m[k]
        elif isinstance(m, dict):
            m = m.get(k)
        else:
            return None
    return m


def _cast(v: Any, kind: str) -> Any:
    """The value as its column's kind, or None (null, or not of that kind)."""
    if v is None:
        return None
    if kind == "str":
        return v if isinstance(v, str) else None
    if kind == "bool":
        return v if isinstance(v, bool) else None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    if kind == "int":
        return v if isinstance(v, int) else (int(v) if float(v).is_integer() else None)
    return float(v)


def tables_from_records(records: list[dict[str, Any]]) -> Tables:
    """The records of :func:`fusion_svc.recording.read_recording` as one table per pipe."""
    known = schemas()
    t_rx = [r.get("t_rx") for r in records if isinstance(r, dict)]
    t_rx = [float(t) for t in t_rx if isinstance(t, (int, float)) and math.isfinite(t)]
    t0 = min(t_rx) if t_rx else 0.0
    tables: dict[str, Table] = {}
    skipped: dict[str, int] = {}
    for r in records:
        pipe, frame = r.get("pipe"), r.get("frame")
        if not isinstance(pipe, str) or not isinstance(frame, dict):
            why = "records without a pipe name and a frame map"
            skipped[why] = skipped.get(why, 0) + 1
            continue
        kind = WORLD if pipe == WORLD else frame.get("type")
        table = tables.get(pipe)
        if table is None:
            if pipe == "status":
                why = "status samples (free-form JSON: `fusion-svc decode` shows them)"
                skipped[why] = skipped.get(why, 0) + 1
                continue
            if kind not in known:
                why = f"{pipe}: records of unknown type {kind!r}"
                skipped[why] = skipped.get(why, 0) + 1
                continue
            table = tables[pipe] = Table(pipe, kind, known[kind])
            table.data = {c.name: [] for c in table.columns}
        elif kind != table.kind:
            why = f"{pipe}: records of type {kind!r} on a pipe of {table.kind!r}"
            skipped[why] = skipped.get(why, 0) + 1
            continue
        for c in table.columns:
            v = _cast(r.get("t_rx") if not c.path else _get(frame, c.path), c.kind)
            if c.rel:
                v = None if v is None else v - t0
            table.data[c.name].append(v)
    return Tables(tables, t0, skipped)


# ---------------------------------------------------------------- writers


def write_csv(t: Tables, outdir: str | Path) -> list[Path]:
    """One ``<pipe>.csv`` per table (a null is an empty cell); returns the files written."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for pipe, table in t.tables.items():
        path = out / f"{pipe}.csv"
        names = [c.name for c in table.columns]
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(names)
            for row in zip(*(table.data[n] for n in names), strict=True):
                w.writerow("" if v is None else v for v in row)
        written.append(path)
    return written


def mat_name(name: str) -> str:
    """A pipe or column name as a MATLAB identifier: ``x[0]`` → ``x_0``, ``a.b`` → ``a_b``."""
    s = re.sub(r"\[(\d+)\]", r"_\1", name)
    s = re.sub(r"\W", "_", s)
    return s if re.match(r"[A-Za-z]", s) else f"x_{s}"


def _mat_column(values: list[Any], kind: str) -> np.ndarray:
    if kind == "str":
        cells = np.empty((len(values), 1), dtype=object)
        for i, v in enumerate(values):
            cells[i, 0] = "" if v is None else v
        return cells
    if kind in ("int", "bool") and all(v is not None for v in values):
        return np.array(values, dtype=np.int64 if kind == "int" else bool).reshape(-1, 1)
    return np.array([np.nan if v is None else float(v) for v in values], float).reshape(-1, 1)


def write_mat(t: Tables, path: str | Path, *, source: str = "") -> Path:
    """All tables into one MATLAB v5 file (see the module docstring for the layout)."""
    from scipy.io import savemat

    doc: dict[str, Any] = {"recording": {"file": source, "t0": t.t0}}
    for pipe, table in t.tables.items():
        doc[mat_name(pipe)] = {
            mat_name(c.name): _mat_column(table.data[c.name], c.kind) for c in table.columns
        }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    savemat(path, doc, format="5", long_field_names=True, do_compression=True)
    return path


def write_parquet(t: Tables, outdir: str | Path) -> list[Path]:
    """One ``<pipe>.parquet`` per table, columns typed (float64, int64, bool, string; null
    where null). Raises :class:`ConfigError` naming the extra when pyarrow is absent."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ConfigError(
            "export --parquet: needs pyarrow, which is not installed; install the extra: "
            "pip install 'fusion-svc[parquet]'"
        ) from None
    types_ = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "str": pa.string()}
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for pipe, table in t.tables.items():
        arrays = [pa.array(table.data[c.name], type=types_[c.kind]) for c in table.columns]
        pt = pa.Table.from_arrays(arrays, names=[c.name for c in table.columns])
        path = out / f"{pipe}.parquet"
        pq.write_table(pt, path)
        written.append(path)
    return written


# ---------------------------------------------------------------- the command


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="recording to export (run.msgpack)")
    p.add_argument("--out", metavar="DIR", help="directory for one CSV file per pipe")
    p.add_argument("--mat", metavar="FILE.mat", help="MATLAB v5 file: one struct per pipe")
    p.add_argument(
        "--parquet", metavar="DIR", help="directory for one Parquet file per pipe (needs pyarrow)"
    )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def run(args: argparse.Namespace) -> int:
    if not (args.out or args.mat or args.parquet):
        raise ConfigError("export: expected at least one of --out DIR, --mat FILE, --parquet DIR")
    records, dec = read_recording(args.file)
    t = tables_from_records(records)
    for why, n in t.skipped.items():  # the status samples are expected: no warning for them
        (log.info if why.startswith("status samples") else log.warning)(
            "export: skipped %d %s", n, why
        )
    if dec.garbage_bytes or dec.rejected:
        log.warning(
            "export: %s: skipped %d garbage byte(s), %d non-map object(s)",
            args.file,
            dec.garbage_bytes,
            dec.rejected,
        )
    if dec.pending:
        log.warning(
            "export: %s ends in %d byte(s) of an incomplete record (a truncated recording): "
            "exported up to its last whole record",
            args.file,
            dec.pending,
        )
    if args.parquet:  # first: the one that can refuse for a missing extra
        for path in write_parquet(t, args.parquet):
            print(f"{path}: {len(t.tables[path.stem])} rows")
    if args.out:
        for path in write_csv(t, args.out):
            print(f"{path}: {len(t.tables[path.name[: -len('.csv')]])} rows")
    if args.mat:
        path = write_mat(t, args.mat, source=Path(args.file).name)
        rows = ", ".join(f"{mat_name(p)} {len(tb)}" for p, tb in t.tables.items())
        print(f"{path}: {rows}")
    return 0
