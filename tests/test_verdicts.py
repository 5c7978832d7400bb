"""The verdict rules of docs/control.md ("How a verdict is written") on constructed outcomes:
ties, all-fail families, few runs, Wilson intervals, overlapping intervals, a clear
separation named with its measure."""

import pytest
from scipy.stats import binomtest

from wievle_ocp.studies.verdicts import (
    MIN_PERCENTILE_RUNS,
    Outcome,
    error_text,
    separation,
    verdict,
    wilson_interval,
)


def _o(name, runs, successes, errors, failed=()):
    return Outcome(name, runs, successes, tuple(errors), tuple(failed))


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    # the textbook score interval, z = 1.96, worked by hand to 3 decimals
    (0, 20, 0.0, 0.161), (10, 20, 0.299, 0.701), (20, 20, 0.839, 1.0), (2, 2, 0.342, 1.0)])
def test_wilson_interval_against_hand_values_and_scipy(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert (lo, hi) == pytest.approx((low, high), abs=5e-4)
    ci = binomtest(k, n).proportion_ci(method="wilson")          # an independent oracle
    assert (lo, hi) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_interval_refuses_impossible_counts():
    with pytest.raises(ValueError, match="3 of 2"):
        wilson_interval(3, 2)
    with pytest.raises(ValueError, match="0 of 0"):
        wilson_interval(0, 0)


def test_exact_equals_are_tied_not_ranked():
    """The issue's `current` family: every controller at 100 % with the same errors; no
    "best" is named, whichever name sorts first."""
    same = (2e-3, 3e-3)
    v = verdict("current", [_o("pid", 2, 2, same), _o("mpc-linear", 2, 2, same),
                            _o("nmpc-rt", 2, 2, same)])
    assert v.outcome == "tied" and v.leaders == ("mpc-linear", "nmpc-rt", "pid")
    assert v.runner_up is None and v.measure is None
    assert v.text.startswith("tied: mpc-linear, nmpc-rt, pid") and "ahead" not in v.text
    # errors within the tie rule (5 % of the larger) still tie; beyond it they do not
    close = verdict("f", [_o("a", 20, 20, [0.100] * 20), _o("b", 20, 20, [0.104] * 20)])
    assert close.outcome == "tied"
    apart = verdict("f", [_o("a", 20, 20, [0.100] * 20), _o("b", 20, 20, [0.110] * 20)])
    assert (apart.outcome, apart.leaders, apart.measure) == ("ahead", ("a",), "final error")


def test_tied_leaders_and_the_measure_that_put_them_ahead_of_the_rest():
    v = verdict("f", [_o("a", 20, 20, [0.01] * 20), _o("b", 20, 20, [0.01] * 20),
                      _o("c", 20, 2, [1.0] * 20)])
    assert (v.outcome, v.leaders, v.runner_up, v.measure) == ("tied", ("a", "b"), "c",
                                                              "success")
    assert v.text == ("tied: a, b (the runs do not separate them: success 100 % each, 20 runs "
                      "each); a ahead of c: 100 % against 10 % success (20 runs each)")


def test_all_failed_family_is_not_ranked_and_says_what_failed():
    """The issue's case: 12.8 m against 13.5 m among failures is no ranking."""
    v = verdict("estimation", [
        _o("pid", 2, 0, (12.8, 13.1), [("position", 2), ("depth", 1)]),
        _o("mpc-linear", 2, 0, (13.5, 13.6), [("position", 2)])])
    assert (v.outcome, v.leaders, v.runner_up) == ("all failed", (), None)
    assert v.text == ("no controller succeeded (0 of 2 runs each), not ranked; final error: "
                      "mpc-linear 2 runs: 13.5 m, 13.6 m; pid 2 runs: 12.8 m, 13.1 m; failed "
                      "checks: mpc-linear position 2 of 2; pid position 2 of 2, depth 1 of 2")
    same = verdict("f", [_o("a", 1, 0, (3.0,), [("yaw", 1)]), _o("b", 1, 0, (4.0,),
                                                                [("yaw", 1)])])
    assert same.text.endswith("(0 of 1 run each), not ranked; final error: a 1 run: 3 m; "
                              "b 1 run: 4 m; failed checks: yaw 1 of 1 (every controller)")


def test_two_runs_are_listed_never_summarised_as_percentiles():
    """2 runs: the runs themselves ("2 runs: 6.4e-07 m, 5.17 m"), not "5.17 / 5.17"."""
    assert error_text([6.4e-7, 5.17]) == "2 runs: 6.4e-07 m, 5.17 m"
    v = verdict("mismatch", [_o("pid", 2, 1, (6.4e-7, 5.17), [("position", 1)]),
                             _o("lqr", 2, 1, (6.4e-7, 5.17), [("position", 1)])])
    assert v.outcome == "tied"
    # few runs: separated on error only when every run of one ended closer than every run
    # of the other (the medians of 2 runs would decide on one run)
    overlap = verdict("f", [_o("a", 2, 2, (0.001, 0.09)), _o("b", 2, 2, (0.05, 0.06))])
    assert overlap.outcome == "tied"
    apart = verdict("f", [_o("a", 2, 2, (0.001, 0.002)), _o("b", 2, 2, (0.05, 0.06))])
    assert apart.leaders == ("a",) and apart.measure == "final error"
    assert apart.text.endswith("final error 2 runs: 0.001 m, 0.002 m against 2 runs: "
                               "0.05 m, 0.06 m")
    assert "median" not in apart.text and "percentile" not in apart.text


def test_twenty_runs_give_median_and_95th_percentile():
    errors = [0.01 * (i + 1) for i in range(20)]          # 0.01 .. 0.20 m
    assert MIN_PERCENTILE_RUNS <= 20
    # the next run up, as the report's tables: the 11th and the 20th of 20 sorted values
    assert error_text(errors) == "median 0.11 m, 95th percentile 0.2 m"
    assert error_text(errors[:MIN_PERCENTILE_RUNS - 1]).startswith(
        f"{MIN_PERCENTILE_RUNS - 1} runs: 0.01 m, ")


def test_overlapping_intervals_are_not_ranked_on_success():
    """16/20 against 12/20: [0.584, 0.919] and [0.387, 0.781] overlap, so success alone
    does not rank them; with equal errors they are tied."""
    a, b = _o("a", 20, 16, [0.05] * 20), _o("b", 20, 12, [0.05] * 20)
    assert wilson_interval(16, 20)[0] < wilson_interval(12, 20)[1]
    assert separation(a, b) is None
    v = verdict("f", [a, b])
    assert v.outcome == "tied" and "a 80 %, b 60 %" in v.text
    # the error can still separate them, and the verdict says success did not
    c = _o("c", 20, 12, [0.5] * 20)
    v = verdict("f", [a, c])
    assert (v.leaders, v.measure) == (("a",), "final error")
    assert "success 80 % against 60 % does not separate them" in v.text


def test_clear_separation_is_named_with_its_measure_in_plain_words():
    """17/20 against 8/20: [0.640, 0.948] and [0.219, 0.613] do not overlap."""
    v = verdict("mismatch", [_o("pid", 20, 8, [0.5] * 20), _o("mpc-linear", 20, 17,
                                                              [0.02] * 20)])
    assert (v.outcome, v.leaders, v.runner_up, v.measure) == ("ahead", ("mpc-linear",), "pid",
                                                              "success")
    assert v.text == "mpc-linear ahead of pid: 85 % against 40 % success (20 runs each)"
    assert v.as_dict() == {"family": "mismatch", "outcome": "ahead", "leaders": ["mpc-linear"],
                           "runner_up": "pid", "measure": "success", "text": v.text}


def test_two_runs_cannot_separate_on_success():
    """2/2 against 0/2: the Wilson intervals [0.342, 1] and [0, 0.658] overlap, so two runs
    read as two runs (no "ahead" on success); what is left is the errors."""
    v = verdict("f", [_o("a", 2, 2, (0.01, 0.02)), _o("b", 2, 0, (0.01, 0.03),
                                                     [("depth", 2)])])
    assert wilson_interval(2, 2)[0] < wilson_interval(0, 2)[1]
    assert v.outcome == "tied" and v.measure is None and "ahead" not in v.text


def test_outcome_from_rows_counts_raised_runs_as_failures():
    rows = [{"success": True, "final_error_m": 0.01, "failed_checks": []},
            {"success": False, "final_error_m": 3.0, "failed_checks": ["position", "depth"]},
            {"success": False, "error": "RuntimeError: boom"}]
    o = Outcome.from_rows("pid", rows)
    assert (o.runs, o.successes, o.final_errors_m) == (3, 1, (0.01, 3.0))
    assert o.failed_checks == (("depth", 1), ("position", 1), ("raised", 1))
