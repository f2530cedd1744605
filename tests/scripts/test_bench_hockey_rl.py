"""scripts/bench_hockey_rl.py (issue 5, point 5): argument errors, a --quick run (slow), the full
measurement (slow)."""
import json
import os
import subprocess
import sys

import pytest

from _script import load as _load

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "bench_hockey_rl.py")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}


def _run(args, timeout):
    return subprocess.run([sys.executable, SCRIPT, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env=ENV)


@pytest.mark.parametrize("flag, value", [("--episodes", "0"), ("--n-components", "0"), ("--n-reuse", "0"),
                                         ("--rbf-centres", "1"), ("--rbf-width", "0"), ("--min-std", "-1"),
                                         ("--entropy-gamma", "1.5")])
def test_bad_settings_are_rejected_naming_the_option(tmp_path, flag, value):
    proc = _run(["--json", str(tmp_path / "x.json"), flag, value], timeout=120)
    assert proc.returncode == 2 and flag in proc.stderr
    assert not (tmp_path / "x.json").exists()


@pytest.mark.slow
def test_quick_run_writes_the_curve_and_before_after(tmp_path):
    out, png = tmp_path / "rl.json", tmp_path / "rl.png"
    proc = _run(["--json", str(out), "--png", str(png), "--quick", "--n-envs", "1"], timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["settings"]["quick"] and data["episodes_used"] == 8
    assert [r["episodes"] for r in data["learning_curve"]] == [0, 4, 8]
    assert data["settings"]["table_angle_range"] == [-30.0, 30.0]
    for key in ("before", "after"):
        row = data[key]
        assert row["n"] == 4 and 0 <= row["wilson95"][0] <= row["success_rate"] <= row["wilson95"][1] <= 1
    assert all(-30 <= c[0] <= 30 for c in data["eval_contexts"])
    assert png.exists() and png.stat().st_size > 10_000
    assert "before" in proc.stdout and "Wilson" in proc.stdout


@pytest.mark.slow
def test_full_measurement_reproduces_the_documented_numbers(tmp_path):
    """The documented measurement with the script's defaults (rbf context features, entropy bound
    0.99; demonstration seed 0, seed 0, 2,000 episodes, 100 targets over [-30, 30] degrees; 6-12 min
    with 2 workers, the README's "Slow checks" has the last measured time): before 53/100, after 65/100 (script docstring; the earlier quadratic
    row, 58/100, is ``--context-features quadratic --entropy-gamma 0``).  The run is seeded, so on
    this machine it reproduces exactly; the tolerance of 2 / 3 shots allows for floating-point
    differences of other BLAS builds flipping marginal shots, but not always: a round-off neighbour
    of the run (commit f5ff19f, the start covariance one projection different) ended at 70, so another
    build can fail this check while the refinement works (README, robot hockey)."""
    out = tmp_path / "rl.json"
    proc = _run(["--json", str(out), "--n-envs", "2"], timeout=3 * 3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["episodes_used"] == 2000 and len(data["learning_curve"]) == 6
    assert abs(data["before"]["successes"] - 53) <= 2
    assert data["settings"]["context_features"] == "rbf" and data["settings"]["entropy_gamma"] == 0.99
    assert abs(data["after"]["successes"] - 65) <= 3


def _script():
    return _load("bench_hockey_rl")


def test_summary_splits_inside_and_outside_the_demonstrated_angles():
    """``_summary`` on fixed inputs: the closed demonstrated range (both ends inside), the successes
    per side, the Wilson interval of the whole evaluation."""
    import numpy as np

    b = _script()
    row = {"episodes": 400, "eval_return": -3.5, "eval_successes": [True, False, True, True, False, True]}
    contexts = np.array([[-20.0], [-10.0], [0.0], [10.0], [15.0], [-25.0]])
    out = b._summary(row, contexts, (-10.0, 10.0))
    assert (out["successes"], out["n"], out["success_rate"], out["episodes"], out["mean_return"]) == (4, 6, 4 / 6, 400, -3.5)
    assert out["inside_demonstrated"] == {"n": 3, "successes": 2, "success_rate": 2 / 3}      # -10, 0, 10
    assert out["outside_demonstrated"] == {"n": 3, "successes": 2, "success_rate": 2 / 3}     # -20, 15, -25
    assert out["wilson95"] == list(b.wilson_interval(4, 6))
    # every target inside: the outside has no rate rather than 0
    assert b._summary(row, contexts, (-30.0, 30.0))["outside_demonstrated"] == {"n": 0, "successes": 0,
                                                                                 "success_rate": None}


def test_paired_change_counts_gained_and_lost_with_an_exact_mcnemar_test():
    b = _script()
    before = [True, True, False, False, False, True]
    after = [True, False, True, True, False, True]
    out = b.paired_change(before, after)
    assert (out["gained"], out["lost"], out["both"], out["neither"]) == (2, 1, 2, 1)
    assert out["mcnemar_p"] == pytest.approx(1.0)                 # 2 * P(X <= 1 | 3, 1/2) = 2 * 4/8, capped
    assert b.paired_change([False] * 6, [True] * 6)["mcnemar_p"] == pytest.approx(2 / 64)
    assert b.paired_change([True, False], [True, False]) == {"gained": 0, "lost": 0, "both": 1, "neither": 1,
                                                             "mcnemar_p": 1.0}
    # swapping before and after swaps gained and lost, the test is two-sided
    rev = b.paired_change(after, before)
    assert (rev["gained"], rev["lost"], rev["mcnemar_p"]) == (1, 2, out["mcnemar_p"])
    with pytest.raises(ValueError, match="before and after"):
        b.paired_change([True], [True, False])


def test_shipped_json_before_after_and_paired_change_recompute():
    """The shipped run's before/after rows are ``_summary`` of its first and last evaluation, and the
    docstring's and README's "17 gained and 5 lost, exact two-sided McNemar p = 0.017" is
    ``paired_change`` of the same evaluations."""
    b = _script()
    with open(os.path.join(ROOT, "scripts", "results", "bench_hockey_rl.json")) as f:
        data = json.load(f)
    evals = [c for c in data["curve"] if c.get("eval_success") is not None]
    demo_range = data["settings"]["demonstrated_range"]
    assert b._summary(evals[0], data["eval_contexts"], demo_range) == data["before"]
    assert b._summary(evals[-1], data["eval_contexts"], demo_range) == data["after"]
    change = b.paired_change(evals[0]["eval_successes"], evals[-1]["eval_successes"])
    assert (change["gained"], change["lost"]) == (17, 5) and round(change["mcnemar_p"], 3) == 0.017
    # the docstring's split by angle: [-30, -20) 1 -> 6 of 11, ..., [20, 30] 0 -> 1 of 16
    bins = b.successes_by_angle(evals[0]["eval_successes"], evals[-1]["eval_successes"], data["eval_contexts"])
    assert [(r["before"], r["after"], r["n"]) for r in bins] == [(1, 6, 11), (21, 24, 24), (12, 10, 12),
                                                                 (17, 14, 17), (2, 10, 20), (0, 1, 16)]
