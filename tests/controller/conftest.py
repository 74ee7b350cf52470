"""Fixtures shared by the MPC and the closed-loop tests (tests/mpc_fixtures.py)."""

from mpc_fixtures import (  # noqa: F401  (shared tracks and sideslip models)
    analytic_sideslip,
    circle_track,
    narrow_sideslip,
    reverse_track,
    s_track,
    straight_track,
)
