"""The ranges the commands' numeric options share: generous for any real use, finite so that
one call's work and memory stay bounded (a value beyond is refused with exit 2)."""

from __future__ import annotations

MAX_SECONDS = 86_400.0
"""Longest simulated drive or closed loop of one call [s]: a day; longer runs are a loop."""

MAX_LAPS = 100.0
"""Most laps of a closed track in one closed-loop run."""

MAX_SEED = 2**32 - 1
"""Largest seed (seeds are 0 .. 2**32 - 1, what every numpy generator accepts)."""

MAX_JOBS = 1024
"""Most files, sites or cases run in parallel."""
