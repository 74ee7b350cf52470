"""``adt evaluate --cautious``: refused without the graybox controller, in one line."""

from __future__ import annotations

from pathlib import Path

from cli_runner import run


def test_cautious_without_graybox_is_a_one_line_usage_error(tmp_path: Path) -> None:
    proc = run("evaluate", "--controllers", "kinematic", "--cautious", "--duration", "3",
               home=tmp_path, expect=2)
    assert "--cautious" in proc.stderr and "graybox" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_evaluate_json_counts_the_qp_iterations_and_the_capped_steps(tmp_path: Path) -> None:
    from cli_runner import run_json

    ev = run_json("evaluate", "--controllers", "kinematic", "--duration", "6", "--json",
                  "--qp-solver", "osqp", "--qp-max-iter", "10", "--step-budget-ms", "50",
                  "--out", str(tmp_path / "r"), home=tmp_path)
    # a budget given is held on every step, the first one's too (OSQP: every step needs more)
    assert ev["qp_budget"] == {"solver": "osqp", "max_iterations": 10,
                               "cold_max_iterations": 10, "ms": 50.0,
                               "cap_residual_factor": 10.0}
    m = ev["controllers"]["kinematic"]
    assert m["qp_iterations_max"] == 10 and m["qp_iterations_median"] == 10
    assert m["capped_steps"] == 20 == m["capped_last_iterate_steps"] + m[
        "capped_shifted_plan_steps"]
    assert m["infeasible_steps"] == 0
    assert m["fallback_steps"] == m["capped_shifted_plan_steps"]
    summary = (tmp_path / "r" / "summary.md").read_text()
    assert "| QP iter |" in summary and "| capped |" in summary
