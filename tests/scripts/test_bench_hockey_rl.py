"""scripts/bench_hockey_rl.py (issue 5, point 5): argument errors, a --quick run (slow), the full
measurement (slow)."""
import json
import os
import subprocess
import sys

import pytest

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
    differences of other BLAS builds flipping marginal shots."""
    out = tmp_path / "rl.json"
    proc = _run(["--json", str(out), "--n-envs", "2"], timeout=3 * 3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["episodes_used"] == 2000 and len(data["learning_curve"]) == 6
    assert abs(data["before"]["successes"] - 53) <= 2
    assert data["settings"]["context_features"] == "rbf" and data["settings"]["entropy_gamma"] == 0.99
    assert abs(data["after"]["successes"] - 65) <= 3
