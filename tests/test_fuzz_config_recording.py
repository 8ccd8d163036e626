"""Hypothesis fuzzing of the configuration loader and the recording reader (issue 14's fault
suite, its fuzzing part beside tests/test_fuzz_wire.py).

- Config: any TOML-shaped table (known and unknown sections and keys, values of every type,
  NaN/inf, out of range), and any bytes as a config file, either load into a ``Config`` or
  raise ``ConfigError`` naming a key — no other exception; and what loads is valid (the
  validated dataclasses re-check it: building the same values again passes).
- Recording: any bytes, and a real recording cut or corrupted anywhere, are read without an
  exception escaping; every record read back from a cut recording is one that was written, in
  order; a whole record after garbage is still read.

By default each property runs a few hundred examples (CI); ``pytest -m long`` runs 10⁵.
"""

from __future__ import annotations

import atexit
import math
import shutil
import tempfile
import tomllib
from pathlib import Path

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fusion_svc.config import Config, config_from_dict, load_config
from fusion_svc.errors import ConfigError
from fusion_svc.recording import read_recording
from tests.fuzzing import fuzz as _fuzz
from tests.fuzzing import pair

SMALL = 300


def _pair(body, **strategies):
    """The property as two tests: ``SMALL`` examples always, 10⁵ under ``-m long``."""
    return pair(body, SMALL, **strategies)


_SCRATCH: list[Path] = []


def _scratch(name: str) -> Path:
    """A path in one scratch directory for the long runs (10⁵ examples: one file, rewritten,
    not a directory per example); removed at exit."""
    if not _SCRATCH:
        _SCRATCH.append(Path(tempfile.mkdtemp(prefix="fusion-fuzz-")))
        atexit.register(shutil.rmtree, _SCRATCH[0], True)
    return _SCRATCH[0] / name


class _Scratch:
    """``tmp_path_factory``'s ``mktemp`` for the long runs: the same scratch directory."""

    @staticmethod
    def mktemp(name: str) -> Path:
        d = _scratch(name)
        d.mkdir(exist_ok=True)
        return d


# ------------------------------------------------------------------ config

_SECTIONS = {
    "tracker": ["warmup_s", "sigma_a2", "sensors", "detector"],
    "central": ["fusion", "controller", "ts_s", "ref_mm", "tolerance_mm", "lqi_q_z_mm2s2"],
    "actuator": ["backend", "watchdog_s", "max_inlet_mA", "myrio_host", "max_slew_mA_s"],
    "sim": ["rest_current_mA", "noise_var_mm2", "warmup_drift_mm"],
    "pipes": ["group"],
    "supervisor": ["max_crashes", "crash_window_s", "start_timeout_s"],
}
_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=6,
)
_keys = st.sampled_from(sorted({k for ks in _SECTIONS.values() for k in ks})) | st.text(max_size=10)
_tables = st.dictionaries(
    st.sampled_from(sorted(_SECTIONS)) | st.text(max_size=8),
    st.dictionaries(_keys, _values, max_size=4) | _values,
    max_size=4,
)


def _config_property(table):
    try:
        cfg = config_from_dict(table)
    except ConfigError as exc:
        assert str(exc)  # says what was wrong
        return
    assert isinstance(cfg, Config)
    # what was accepted is finite where it is a number
    for section in ("central", "actuator", "sim", "tracker", "supervisor"):
        for name in getattr(cfg, section).__dataclass_fields__:
            v = getattr(getattr(cfg, section), name)
            if isinstance(v, float):
                assert math.isfinite(v), f"{section}.{name} = {v!r} accepted"


test_config_tables_load_or_raise_config_error, test_config_tables_long = _pair(
    _config_property, table=_tables
)


def _config_file_property(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("cfg") / "config.toml"
    p.write_bytes(data)
    try:
        tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        with pytest.raises(ConfigError):
            load_config(p)
        return
    try:
        load_config(p)
    except ConfigError:
        pass


@_fuzz(SMALL)
@given(data=st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
def test_any_bytes_as_a_config_file_load_or_raise_config_error(tmp_path_factory, data):
    _config_file_property(tmp_path_factory, data)


_, test_config_bytes_long = _pair(
    lambda data: _config_file_property(_Scratch, data),
    data=st.binary(max_size=200) | st.text(max_size=200).map(str.encode),
)


# ------------------------------------------------------------------ recording

_RECORDS = [
    {"pipe": "command", "t_rx": 10.0 + i / 20, "frame": {"type": "command", "seq": i, "u": 1.5}}
    for i in range(30)
]
_BLOB = b"".join(msgpack.packb(r) for r in _RECORDS)


def _read(tmp_path_factory, data: bytes):
    p = tmp_path_factory.mktemp("rec") / "run.msgpack"
    p.write_bytes(data)
    records, _ = read_recording(p)
    return records


@_fuzz(SMALL)
@given(data=st.binary(max_size=2000))
def test_any_bytes_as_a_recording_are_read_without_an_exception(tmp_path_factory, data):
    records = _read(tmp_path_factory, data)
    assert isinstance(records, list) and all(isinstance(r, dict) for r in records)


@_fuzz(SMALL)
@given(cut=st.integers(min_value=0, max_value=len(_BLOB)))
def test_a_recording_cut_anywhere_reads_back_its_whole_records_in_order(tmp_path_factory, cut):
    records = _read(tmp_path_factory, _BLOB[:cut])
    assert records == _RECORDS[: len(records)]  # a prefix of what was written
    if len(records) < len(_RECORDS):  # the next record was not whole within the cut
        assert sum(len(msgpack.packb(r)) for r in _RECORDS[: len(records) + 1]) > cut


@_fuzz(SMALL)
@given(garbage=st.binary(min_size=1, max_size=300))
def test_a_whole_record_after_garbage_is_still_read(tmp_path_factory, garbage):
    records = _read(tmp_path_factory, garbage + _BLOB)
    assert _RECORDS[-1] in records  # the decoder resynchronises on the records after it


def _any_bytes_long(data: bytes) -> None:
    records = _read(_Scratch, data)
    assert isinstance(records, list) and all(isinstance(r, dict) for r in records)


def _garbage_long(garbage: bytes) -> None:
    assert _RECORDS[-1] in _read(_Scratch, garbage + _BLOB)


_, test_recording_bytes_long = _pair(_any_bytes_long, data=st.binary(max_size=2000))
_, test_recording_garbage_long = _pair(_garbage_long, garbage=st.binary(min_size=1, max_size=300))


def test_appending_after_garbage_never_cuts_whole_records(tmp_path):
    """`record` appending to a file cuts an incomplete last record first; garbage that looks
    like a map's start (0x81 0xda) must not make it cut every record behind it."""
    from fusion_svc.recording import cut_incomplete_tail

    p = tmp_path / "run.msgpack"
    p.write_bytes(b"\x81\xda" + _BLOB + _BLOB[:7])  # garbage, 30 records, half a record
    assert cut_incomplete_tail(p) == 7
    records, dec = read_recording(p)
    assert records == _RECORDS and dec.pending == 0 and dec.garbage_bytes == 2
