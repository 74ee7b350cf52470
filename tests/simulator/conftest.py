"""Shared fixture: smooth synthetic sensor streams for the CAN writer."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from tests.can_streams import Stream, make_streams


@pytest.fixture(scope="session")
def streams_factory() -> Callable[[float], list[Stream]]:
    return make_streams
