"""The fast subset's share of a parametrized check (README: Tests)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import pytest

SLOW = pytest.mark.slow


def fast_first(values: Iterable[Any], keep: int = 1) -> list[Any]:
    """``values`` for ``parametrize``: the first ``keep`` run in the fast subset, the rest
    only in the whole suite (marked ``slow``). For checks that repeat one equality over
    more scenarios, plant orders or sizes: the fast subset keeps a case of each check."""
    return [v if i < keep else pytest.param(v, marks=SLOW) for i, v in enumerate(values)]
