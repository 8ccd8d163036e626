"""Loading: a TOML file, parsed into tables, built key by key into frozen dataclasses.

Part of :mod:`fusion_svc.config`, split from it by size (STYLE rule 2); import
:func:`~fusion_svc.config.load_config` and :func:`~fusion_svc.config.config_from_dict` from
:mod:`fusion_svc.config`, which re-exports :func:`unknown_key_message` too. This is the
machinery, which knows nothing of the schema (the sections' dataclasses live in
:mod:`fusion_svc.config`, :mod:`fusion_svc.config_tracker` and
:mod:`fusion_svc.config_central`): it reads the file (:func:`read_toml`), refuses unknown keys
with the closest known name (:func:`unknown_key_message`) and checks each value's type against
its field's annotation (:func:`build_section`), while each dataclass checks its own ranges.
Standard library only.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import difflib
import math
import tomllib
import typing
from pathlib import Path
from typing import Any

from .config_base import check
from .errors import ConfigError

__all__ = ["build_section", "read_toml", "unknown_key_message"]


def _coerce(key: str, tp: Any, value: Any, default: Any) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return build_section(tp, value, key, base=default)
    if origin in (dict, collections.abc.Mapping):
        check(isinstance(value, dict), key, "a table", value)
        _, vtype = typing.get_args(tp)
        out = dict(default or {})
        for k, v in value.items():
            out[k] = _coerce(f"{key}.{k}", vtype, v, (default or {}).get(k))
        return out
    if tp is float:
        check(
            isinstance(value, (int, float)) and not isinstance(value, bool), key, "a number", value
        )
        check(math.isfinite(value), key, "a finite number", value)
        return float(value)
    if tp is int:
        check(isinstance(value, int) and not isinstance(value, bool), key, "an integer", value)
        return value
    if tp is str:
        check(isinstance(value, str), key, "a string", value)
        return value
    if tp is bool:
        check(isinstance(value, bool), key, "true or false", value)
        return value
    raise ConfigError(f"config: {key} has unsupported type {tp!r}")  # pragma: no cover


def unknown_key_message(key: str, known: typing.Iterable[str]) -> str:
    """The error for an unknown ``key`` (dotted, e.g. ``central.fuson``): the closest known
    name of its table (:func:`difflib.get_close_matches`), if one is close, then all of them."""
    leaf = key.rpartition(".")[2]
    names = sorted(known)
    close = difflib.get_close_matches(leaf, names, n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"config: unknown key {key!r}{hint}; known: {', '.join(names)}"


def build_section(cls: type, data: Any, prefix: str, *, base: Any = None) -> Any:
    """Build the frozen dataclass ``cls`` from the table ``data``, key by key.

    Parameters
    ----------
    cls : a dataclass whose fields are ``float``, ``int``, ``str``, ``bool``, a
        ``Mapping[str, ...]`` of these or another such dataclass (a nested table)
    data : the parsed TOML table; a key that is not a field of ``cls`` is refused with
        :func:`unknown_key_message`
    prefix : the table's dotted name in the file (``tracker.sensors.xbox360``; ``""`` for
        the top level), which every error message names
    base : the values of the keys ``data`` does not set; ``None``: ``cls()``'s defaults

    Returns
    -------
    ``cls(**fields)``, so the dataclass's own ``__post_init__`` checks the values' ranges.

    Raises
    ------
    ConfigError
        naming the key, the expected and the found value.
    """
    check(isinstance(data, dict), prefix or "config", "a table", data)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            raise ConfigError(unknown_key_message(f"{prefix}.{k}" if prefix else k, names))
    base = base if base is not None else cls()
    kwargs = {}
    for f in dataclasses.fields(cls):
        default = getattr(base, f.name)
        if f.name in data:
            key = f"{prefix}.{f.name}" if prefix else f.name
            kwargs[f.name] = _coerce(key, hints[f.name], data[f.name], default)
        else:
            kwargs[f.name] = default
    return cls(**kwargs)


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read the TOML file ``path`` into plain tables (not yet checked against a schema).

    Raises
    ------
    ConfigError
        when the file cannot be read, is not UTF-8 or is not TOML, naming the file.
    """
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")  # as TOML says: no newline translation
    except OSError as exc:
        raise ConfigError(f"config: cannot read {p}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8
        bad = exc.object[exc.start : exc.start + 1]
        raise ConfigError(f"config: {p} is not UTF-8 text (byte {exc.start}: {bad!r})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: {p} is not valid TOML: {exc}") from None
    return data
