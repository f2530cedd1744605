"""Smoke test of scripts/bench_via_point.py --quick: JSON layout and the optimal row's check."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "bench_via_point.py")

REPRODUCTION = {"optimal", "promp_ridge", "promp_jerk", "model_free_gaussian", "dmp", "inv_cov"}
COMBINATION = {"optimal", "promp", "dmp", "inv_cov"}


def test_quick_run_writes_the_table_2_2_layout(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--quick"], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert set(data["reproduction"]) == REPRODUCTION
    assert set(data["combination"]) == COMBINATION
    settings = data["settings"]
    assert settings["quick"] and settings["trials"] == 2 and settings["reproductions"] == 200
    assert settings["promp"]["n_basis"] >= 2
    for section, names in (("reproduction", REPRODUCTION), ("combination", COMBINATION)):
        for name in names:
            entry = data[section][name]
            assert np.isfinite(entry["mean"]) and entry["mean"] > 0 and entry["std"] > 0
            assert len(entry["trial_means"]) == 2 and entry["n_reproductions"] == 400
        opt = data[section]["optimal"]
        # the LQR reproductions agree with the exact Riccati expected cost within the stated tolerance
        tol = opt["agreement_tolerance_se"] * opt["standard_error"]
        assert abs(opt["mean"] - opt["exact_expected_cost"]) <= tol
        assert opt["agrees_with_exact"]
        for name in names - {"optimal"}:
            if name in ("dmp", "inv_cov", "model_free_gaussian"):
                assert len(data[section][name]["tuned"]) == 2
    assert abs(data["reproduction"]["optimal"]["exact_expected_cost"] - 32079) < 1
    # the model-based ProMP controller is close to optimal even in the quick run
    assert data["reproduction"]["promp_ridge"]["ratio_to_optimal"] < 1.3
    # the product's mean misses the four via-points by a few centimetres (README, Table 2.2 discussion)
    miss = data["combination"]["promp"]["product_mean_via_miss"]
    assert np.shape(miss["per_trial"]) == (2, 4) and len(miss["via_points"]) == 4
    assert 0 < miss["abs_min"] <= miss["abs_median"] <= miss["abs_max"] < 0.2
    assert "x optimal" in proc.stdout and "wall time" in proc.stdout


@pytest.mark.slow
def test_full_run_meets_the_issue_targets(tmp_path):
    """Issue 2, acceptance 3 (about 100 s): ProMP (jerk) <= 1.10 x optimal, ProMP (ridge)
    <= 1.15 x and the co-activated ProMP <= 1.625 x its optimal, 10 trials x 1000 reproductions."""
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out)], capture_output=True, text=True,
                          timeout=3600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["reproduction"]["promp_jerk"]["ratio_to_optimal"] <= 1.10
    assert data["reproduction"]["promp_ridge"]["ratio_to_optimal"] <= 1.15
    assert data["combination"]["promp"]["ratio_to_optimal"] <= 1.625
    for section in ("reproduction", "combination"):
        assert data[section]["optimal"]["agrees_with_exact"]
