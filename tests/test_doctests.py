"""The examples in the docstrings run and print what they say (every module that has one)."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "scgan_zoo"
MODULES = sorted(
    ".".join(("scgan_zoo", *p.relative_to(PACKAGE).with_suffix("").parts)).removesuffix(".__init__")
    for p in PACKAGE.rglob("*.py") if ">>> " in p.read_text()
)


def test_the_metrics_have_examples() -> None:
    assert {"scgan_zoo.metrics.functional.displacement", "scgan_zoo.metrics.functional.offroad"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
