"""scripts/diagnose_hockey_angle_spread.py (issue 5, acceptance 1 diagnosis): arguments, and a tiny run."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "diagnose_hockey_angle_spread.py")


@pytest.mark.parametrize("args, name", [(["--n", "2"], "--n"), (["--half-ranges", "0"], "--half-ranges"),
                                        (["--half-ranges", "45"], "--half-ranges")])
def test_rejects_bad_arguments(tmp_path, args, name):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), *args],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and name in proc.stderr


def test_the_full_half_range_is_the_benchmarks_angle_set(tmp_path):
    """``--half-ranges 20`` records exactly the task's angle set of that seed (the benchmark's), and
    its rows are the angle-set cost ratios of the played-back fits and ProMP samples."""
    from promp_gym.demonstrations import collect_demonstration_sets
    from promp_gym.experiments.hockey import ENV_ID, costs

    out = tmp_path / "spread.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--half-ranges", "20", "--n", "3"],
                          capture_output=True, text=True, timeout=600, cwd=ROOT,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    row, = json.loads(out.read_text())["rows"]
    ds = collect_demonstration_sets(ENV_ID, names=["angle"], seed=0)["angle"]
    dist = np.array([ep["infos"]["rest_distance"] for ep in ds.episodes])
    assert row["demo_angle_cost"] == pytest.approx(float(np.mean(costs(0.0, dist)["angle_cost"])), rel=1e-12)
    assert row["impact_speed"]["promp_samples"]["n"] == 3 and row["impact_speed"]["demo_fits"]["n"] == 10
    assert set(row["over_demo_cost"]) == {"demo_fits", "promp_samples"}
    assert all(v > 0 for v in row["over_demo_cost"].values())
