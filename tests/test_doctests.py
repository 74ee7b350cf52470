"""The examples in the public entry points' docstrings run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["adt.sideslip.runtime", "adt.registry.store", "adt.pipeline.dataset",
           "adt.gp_training.train", "adt.evaluation.evaluate"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0
    assert result.failed == 0
