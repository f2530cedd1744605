"""scripts/bench_hockey.py (issue 5, Fig. 2.12 / Table 2.4): its arguments, and (slow) a --quick run.

The experiments themselves are tested in process in tests/experiments/test_hockey_experiments.py.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "bench_hockey.py")
PRIMITIVES = {"distance", "angle", "union", "product", "conditioned"}
COSTS = ("distance_cost", "angle_cost", "combination_cost")


@pytest.mark.slow
def test_quick_run_writes_every_part(tmp_path):
    out, fig = tmp_path / "bench.json", tmp_path / "fig.png"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--figure", str(fig), "--quick"],
                          capture_output=True, text=True, timeout=600, cwd=ROOT,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["settings"]["quick"] and data["settings"]["episodes"] == 3
    assert set(data["demonstrations"]) == {"distance", "angle"} and set(data["reproductions"]) == PRIMITIVES
    for name, row in {**data["demonstrations"], **data["reproductions"]}.items():
        assert len(row["rest_positions"]) == row["episodes"], name
        for c in COSTS:
            assert np.isfinite(row[c]["mean"]) and row[c]["mean"] >= 0, (name, c)
        # the combination cost is the sum of the two (Table 2.4)
        assert abs(row["combination_cost"]["mean"] - row["distance_cost"]["mean"] - row["angle_cost"]["mean"]) < 1e-9
        assert row["unstable"] == 0
    assert data["demonstrations"]["distance"]["episodes"] == 10
    assert len(data["reproductions"]["conditioned"]["target_angles"]) == 3
    lo, hi = data["settings"]["conditioned_context_range"]
    assert all(lo <= a <= hi for a in data["reproductions"]["conditioned"]["target_angles"])
    checks = data["checks"]
    assert isinstance(checks["2_product_below_both"], bool) and 0 <= checks["3_conditioned_success_rate"] <= 1
    # the references of acceptance point 1: the teacher's fresh shots and the playback diagnosis
    assert set(data["teacher"]) == {"distance", "angle"} and data["teacher"]["angle"]["episodes"] == 3
    assert set(checks["1_perfect_reproduction_pass_probability"]) == {"distance", "angle", "both"}
    assert all(0 <= p <= 1 for p in checks["1_perfect_reproduction_pass_probability"].values())
    for name in ("distance", "angle"):
        assert data["diagnosis"][name]["demo_fits"]["episodes"] == 10
        assert data["diagnosis"][name]["promp_samples"]["episodes"] == 3
        assert set(checks["1_diagnosis_over_demo_cost"][name]) == {"demo_fits", "demo_midpoints", "empirical_samples",
                                                                   "promp_samples"}
        speed = checks["1_impact_speed_std"][name]
        assert set(speed) == {"demo_fits", "promp_samples"} and all(v["speed"] > 0 for v in speed.values())
    assert (data["settings"]["feedback"], data["settings"]["covariance_target"]) == ("reference", "closed_loop")
    assert data["settings"]["context_features"] == "quadratic"
    assert fig.stat().st_size > 10_000


def test_rejects_bad_arguments(tmp_path):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--episodes", "0"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and "--episodes" in proc.stderr
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--tracking-gains", "-1", "2"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and "--tracking-gains" in proc.stderr
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--context-features", "rbf"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and "--context-features" in proc.stderr
