"""The promotion gate on its own: its arithmetic, the change it reports, and the decision it
takes from the candidate's and the incumbent's figures."""

from __future__ import annotations

import pytest

from adt.workflows.retrain_gate import NO_INCUMBENT, GateScores, better, change_text, gate

OLD = GateScores(alpha_mae_deg=0.310, lat_err_rms_m=0.250, completed=True)


def test_change_is_relative_and_signed() -> None:
    assert change_text(0.143, 0.310) == "-53.9 %"
    assert change_text(0.2, 0.1) == "+100.0 %"
    assert change_text(None, 0.1) == "n/a" and change_text(0.1, 0.0) == "n/a"


def test_gate_needs_strictly_more_than_the_margin() -> None:
    assert better(0.97, 1.0, 2.0)
    assert not better(0.98, 1.0, 2.0)  # exactly the margin: a tie never promotes
    assert not better(0.985, 1.0, 2.0)
    assert change_text(0.985, 1.0) == "-1.5 %"  # and the text says why
    assert not better(1.0, 1.0, 0.0)


def test_the_first_model_of_a_site_is_promoted() -> None:
    decision = gate(GateScores(None, 9.9, completed=False), None, margin_pct=2.0)
    assert decision.promoted and decision.checks == () and decision.reason == NO_INCUMBENT


def test_better_on_both_promotes_and_says_by_how_much() -> None:
    decision = gate(GateScores(0.143, 0.200, True), OLD, margin_pct=2.0)
    assert decision.promoted and [c.passed for c in decision.checks] == [True, True]
    assert decision.reason == (
        "promoted: alpha MAE 0.143 vs 0.310 deg (-53.9 %; needs better than -2 %); "
        "closed-loop RMS lateral error 0.200 vs 0.250 m (-20.0 %; needs better than -2 %)")


@pytest.mark.parametrize(("candidate", "passed"), [
    (GateScores(0.143, 0.249, True), [True, False]),  # closed loop within the margin
    (GateScores(0.305, 0.200, True), [False, True]),  # open loop within the margin
    (GateScores(None, 0.200, True), [False, True]),   # no held-out MAE to compare
    (GateScores(0.143, 0.100, False), [True, False]),  # better, but did not finish the lap
])
def test_failing_either_check_keeps_the_incumbent(candidate: GateScores, passed: list[bool]
                                                  ) -> None:
    decision = gate(candidate, OLD, margin_pct=2.0)
    assert not decision.promoted and [c.passed for c in decision.checks] == passed
    assert decision.reason.startswith("not promoted: alpha MAE ")
    assert decision.reason.endswith("the candidate did not complete the lap)") == (
        not candidate.completed)


def test_a_missing_incumbent_mae_fails_the_open_loop_check() -> None:
    decision = gate(GateScores(0.1, 0.1, True), GateScores(None, 0.25, True), margin_pct=0.0)
    assert not decision.promoted
    assert decision.checks[0].why == "alpha MAE 0.100 vs n/a deg (n/a; needs better than -0 %)"


def test_the_margin_is_the_same_on_both_checks() -> None:
    candidate = GateScores(0.9 * 0.310, 0.9 * 0.250, True)  # 10 % better on both
    assert gate(candidate, OLD, margin_pct=9.0).promoted
    assert not gate(candidate, OLD, margin_pct=11.0).promoted
