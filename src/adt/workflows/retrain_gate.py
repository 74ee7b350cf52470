"""The promotion gate of retraining, as a pure function of the figures: a candidate replaces
the incumbent only if it is better by the margin open loop and closed loop."""

from __future__ import annotations

from dataclasses import dataclass

NO_INCUMBENT = "no incumbent for this site: the first model is promoted"


@dataclass(frozen=True)
class GateScores:
    """One model's figures on the site: alpha MAE on the held-out rows [deg] (None without
    rows to compute it on) and the gray-box MPC's RMS lateral error on the track [m], with
    whether it completed the drive."""

    alpha_mae_deg: float | None
    lat_err_rms_m: float
    completed: bool


@dataclass(frozen=True)
class GateCheck:
    """One criterion of the gate: passed or not, and the figures that say why."""

    passed: bool
    why: str


@dataclass(frozen=True)
class GateDecision:
    """The gate's verdict: the checks it made (none when there was no incumbent)."""

    checks: tuple[GateCheck, ...]

    @property
    def promoted(self) -> bool:
        """Every check passed (the first model of a site is promoted)."""
        return all(c.passed for c in self.checks)

    @property
    def reason(self) -> str:
        """One line: ``promoted: ...`` or ``not promoted: ...`` with each check's figures."""
        if not self.checks:
            return NO_INCUMBENT
        return (("promoted: " if self.promoted else "not promoted: ")
                + "; ".join(c.why for c in self.checks))


def better(candidate: float, incumbent: float, margin_pct: float) -> bool:
    """Strictly better by at least ``margin_pct`` percent (a tie never promotes)."""
    return candidate < incumbent * (1.0 - margin_pct / 100.0)


def change_text(candidate: float | None, incumbent: float | None) -> str:
    """The candidate's relative change against the incumbent, as '-54.2 %' (or 'n/a')."""
    if candidate is None or incumbent is None or incumbent == 0.0:
        return "n/a"
    return f"{100.0 * (candidate / incumbent - 1.0):+.1f} %"


def _num(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def gate(candidate: GateScores, incumbent: GateScores | None, margin_pct: float
         ) -> GateDecision:
    """Promote ``candidate`` over ``incumbent`` only if its alpha MAE and its closed-loop RMS
    lateral error are both better by ``margin_pct`` percent and it completed the drive; a
    missing MAE on either side fails the open-loop check. No incumbent: promoted.

    >>> from adt.workflows.retrain_gate import GateScores, gate
    >>> new, old = GateScores(0.14, 0.20, True), GateScores(0.31, 0.25, True)
    >>> gate(new, old, margin_pct=2.0).promoted
    True
    >>> gate(old, new, margin_pct=2.0).checks[0].why
    'alpha MAE 0.310 vs 0.140 deg (+121.4 %; needs better than -2 %)'
    """
    if incumbent is None:
        return GateDecision(())
    c_mae, i_mae = candidate.alpha_mae_deg, incumbent.alpha_mae_deg
    open_ok = c_mae is not None and i_mae is not None and better(c_mae, i_mae, margin_pct)
    c_rms, i_rms = candidate.lat_err_rms_m, incumbent.lat_err_rms_m
    closed_ok = candidate.completed and better(c_rms, i_rms, margin_pct)
    return GateDecision((
        GateCheck(open_ok, f"alpha MAE {_num(c_mae)} vs {_num(i_mae)} deg "
                           f"({change_text(c_mae, i_mae)}; needs better than -{margin_pct:g} %)"),
        GateCheck(closed_ok, f"closed-loop RMS lateral error {c_rms:.3f} vs {i_rms:.3f} m "
                             f"({change_text(c_rms, i_rms)}; needs better than "
                             f"-{margin_pct:g} %"
                             + ("" if candidate.completed
                                else "; the candidate did not complete the lap") + ")"),
    ))
