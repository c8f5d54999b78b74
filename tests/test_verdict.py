"""The verdict's bookkeeping on metrics made up for the purpose (no replay): every held metric
reaches ``failed_metrics``, the failure lines and every table, whether or not it has a label."""

import re

import pytest

from capaman_sim.errors import CapamanError
from validate.presentation import METRIC_LABELS, failed_metrics, failure_lines, format_verdict
from validate.report import markdown_report, metric_table
from validate.verdict import TOLERANCE_REASONS, TOLERANCES, Verdict

ENERGY = {"signed": 0.0, "absolute": 1.0, "positive": 0.5, "copper": 0.2}


def made_up_verdict(**held) -> Verdict:
    """Every labelled metric at half its tolerance (or 1e-3 where it has none), the metrics the
    tables read beside them, and ``held`` as {key: (value, tolerance)}."""
    metrics = {key: 0.5 * TOLERANCES.get(key, 2e-3) for key, _, _ in METRIC_LABELS}
    metrics.update(
        energy_analytic=ENERGY, energy_feedback=ENERGY, start_window=0.0125, timestep=5e-4, servo_lambda_h=0.77
    )
    verdict = Verdict(metrics=metrics, tolerances={k: v for k, v in TOLERANCES.items()})
    for key, (value, tolerance) in held.items():
        verdict = verdict.with_metric(key, value, tolerance)
    return verdict


def test_every_held_metric_has_a_label_and_a_reason_that_quotes_what_is_measured():
    labelled = {key for key, _, _ in METRIC_LABELS}
    assert set(TOLERANCES) | {"pinocchio_max_rel"} <= labelled
    assert set(TOLERANCE_REASONS) == set(TOLERANCES) | {"pinocchio_max_rel"}
    for key, reason in TOLERANCE_REASONS.items():
        assert re.search(r"measured( after the start window)? \d\.\de-\d+ to \d\.\de-\d+ on the cases", reason), key
        assert re.search(r"\d\.\de-\d+ to \d\.\de-\d+ on the five optima", reason), key


def test_a_held_metric_without_a_label_fails_and_is_shown_everywhere():
    verdict = made_up_verdict(not_labelled=(2.0, 1.0), feedback_rms_rel=(0.5, TOLERANCES["feedback_rms_rel"]))
    assert not verdict.all_passed
    assert failed_metrics(verdict) == ["feedback_rms_rel", "not_labelled"]  # label order, then the rest
    lines = failure_lines(verdict)
    assert len(lines) == 2 and lines[1].startswith("figure 'not_labelled' = 2.00e+00 exceeds its tolerance 1e+00")
    table = format_verdict("title", verdict).splitlines()
    assert [line.split() for line in table if "not_labelled" in line] == [["not_labelled", "2.00e+00", "1e+00", "NO"]]
    assert table[-1] == "  SOME FIGURES EXCEED THEIR TOLERANCE"
    rows = [row for row in metric_table({"a": verdict}, {"a": "case a"}) if "not_labelled" in row]
    assert rows == ["| not_labelled | 1e+00 | 2.00e+00 **✗** |"]


def test_a_passing_unlabelled_metric_is_shown_and_passes():
    verdict = made_up_verdict(not_labelled=(0.5, 1.0))
    assert verdict.all_passed and failed_metrics(verdict) == []
    assert any(
        line.split()[-1] == "yes" for line in format_verdict("t", verdict).splitlines() if "not_labelled" in line
    )


def test_every_row_of_every_report_table_has_the_headers_column_count(params, cases):
    # the convergence table quotes the servo's refusal, which says "|lambda| h": a bare | there
    # would split its row
    from capaman_sim.simulation.servo import check_timestep
    from capaman_sim.simulation.settings import DEFAULT_GAINS

    with pytest.raises(CapamanError) as refusal:
        check_timestep(params, cases[0].initial_trajectory(), DEFAULT_GAINS["feedback"], 0.001, "feedback servo")
    assert "|lambda| h" in str(refusal.value)
    row = {"loop_timeconst": 0.002, "effective_timeconst": 0.002, "mode": "feedforward"}
    rows = [
        {**row, "timestep": 5e-4, "rms_rel": 2e-5, "loop_violation": 2e-8, "passes": {"feedforward_rms_rel": True}},
        {**row, "timestep": 1e-3, "mode": "feedback", "refused": str(refusal.value)},
        {**row, "timestep": 2e-3, "diverged": "simulation diverged at step 3 (t = 0.0015 s): a loop | opened"},
    ]
    verdicts = {"a": made_up_verdict(), "b": made_up_verdict(not_labelled=(2.0, 1.0))}
    study = {
        "rows": rows,
        "observed_order_feedforward": {"0.002": [4.2]},
        "largest_passing_timestep": {"feedforward_rms_rel": 5e-4, "feedback_rms_rel": None},
    }
    document = {
        "cases": {k: {**v.to_json(), "figure": f"{k}.png", "title": k} for k, v in verdicts.items()},
        "all_passed": False,
        "convergence": {"a": study},
        "calibration": None,
    }
    assert assert_tables_are_whole(markdown_report(document, verdicts, {"a": "a", "b": "b"})) == 2


def table_cells(row: str) -> int:
    """The cells of a Markdown table row: bars that are not escaped, less one."""
    return len(re.findall(r"(?<!\\)\|", row)) - 1


def assert_tables_are_whole(markdown: str) -> int:
    """Every row of every table in ``markdown`` has its header's cell count; returns the tables."""
    tables = 0
    header = None
    for line in markdown.splitlines() + [""]:
        if not line.startswith("|"):
            header = None
            continue
        if header is None:
            header, tables = table_cells(line), tables + 1
        assert table_cells(line) == header, line
    return tables


def test_a_failing_metric_never_reads_as_its_tolerance():
    # 1.00004e-2 fails 1e-2; shown in three digits it would read 1.00e-02, like the tolerance itself
    verdict = made_up_verdict(feedback_rms_rel=(1.00004e-2, 1e-2))
    assert failed_metrics(verdict) == ["feedback_rms_rel"]
    table = "\n".join(metric_table({"k": verdict}, {"k": "case"}))
    printed = format_verdict("case", verdict)
    line = failure_lines(verdict)[0]
    for text in (table, printed, line):
        assert "1.00004e-02" in text and "1.00e-02" not in text, text
    passing = made_up_verdict(feedback_rms_rel=(0.99996e-2, 1e-2))
    assert "1.00e-02 ✓" in "\n".join(metric_table({"k": passing}, {"k": "case"}))  # a pass keeps three digits


def test_a_plan_without_a_start_step_is_not_told_to_use_rest_accel():
    # a failing feedback metric with a start window: the hint offers --rest accel; without one (the
    # plan has zero end accelerations already) it offers a smoother trajectory instead
    stepped = made_up_verdict(feedback_rms_rel=(0.02, 1e-2))
    at_rest = made_up_verdict(feedback_rms_rel=(0.02, 1e-2)).with_metric("start_window", 0.0)
    assert "--rest accel" in failure_lines(stepped)[0]
    assert "--rest accel" not in failure_lines(at_rest)[0] and "smoother" in failure_lines(at_rest)[0]


def test_a_metric_that_fails_because_a_limit_acted_names_the_limit_not_the_servo():
    acted = "motor_1 saturated at the torque limit [-0.5, 0.5] N m (first at t = 0.0005 s, in 600 of 601 steps)"
    verdict = made_up_verdict(
        feedback_rms_rel=(0.5, 1e-2), feedforward_rms_rel=(0.9, 1e-3), inverse_max_rel=(1.0, 1e-12)
    ).with_metric("limits_acted", {"feedback": acted})
    lines = dict(zip(failed_metrics(verdict), failure_lines(verdict), strict=True))
    assert acted in lines["feedback_rms_rel"] and "--rest accel" not in lines["feedback_rms_rel"]
    # the feed-forward run saw no limit, and the inverse replay simulates nothing: their own hints
    assert acted not in lines["feedforward_rms_rel"] and "--dt" in lines["feedforward_rms_rel"]
    assert acted not in lines["inverse_max_rel"]
