"""Hypothesis settings shared by the fuzz tests (tests/test_fuzz_*.py): each property runs as
two tests, a few hundred examples always (CI) and 10⁵ under ``pytest -m long``."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings

LONG = 100_000


def fuzz(n: int):
    """Settings for ``n`` examples: no deadline, no example database, large data allowed."""
    return settings(
        max_examples=n,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


def pair(
    body: Callable[..., Any], n_small: int, /, *, examples: Iterable[dict] = (), **strategies: Any
) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """Two tests of one property: ``n_small`` examples (always) and ``LONG`` (marked ``long``,
    skipped unless ``-m long`` selects it); ``examples`` (keyword dicts) are always run."""

    def build():
        test = given(**strategies)(body)
        for kw in examples:
            test = example(**kw)(test)
        return test

    @pytest.mark.long
    @pytest.mark.timeout(3600)  # pyproject's 300 s is for ordinary tests
    def long(request):
        if "long" not in (request.config.option.markexpr or ""):
            pytest.skip("10⁵ examples: run with -m long")
        fuzz(LONG)(build())()

    return fuzz(n_small)(build()), long
