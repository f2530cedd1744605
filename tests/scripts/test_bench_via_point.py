"""Smoke test of scripts/bench_via_point.py --quick: JSON layout and the optimal row's check."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from _script import load as _load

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


def _script():
    return _load("bench_via_point")


def test_seed_ranges_are_disjoint_and_overlapping_trials_are_refused(tmp_path):
    """Demonstration seeds ``seed + 10000 (i + 1) + j`` (and ``+ 5000``) must stay below the tuning seeds
    ``seed + 1000000 + i``: 99 trials of 200 demonstrations do, 100 do not and are refused by argparse."""
    b = _script()
    assert len(set(b.SEED_OFFSETS.values())) == len(b.SEED_OFFSETS)
    assert b.SEED_OFFSETS["tuning_controller"] not in (b.SEED_OFFSETS["controller"], b.SEED_OFFSETS["evaluation"])
    ranges = b.seed_ranges(10, 200, seed=7)
    assert ranges["demos_trial0"] == (10007, 10206) and ranges["combination_demos_trial9"] == (105007, 105206)
    assert ranges["tuning"] == (1000007, 1000016) and ranges["tuning_controller"] == (4000007, 4000016)
    assert b.overlapping_seed_ranges(ranges) == [] == b.overlapping_seed_ranges(b.seed_ranges(99, 200))
    assert ("tuning", "demos_trial99") in b.overlapping_seed_ranges(b.seed_ranges(100, 200))
    assert b.overlapping_seed_ranges({"a": (0, 100), "b": (10, 20), "c": (30, 40)}) == [("a", "b"), ("a", "c")]
    out = tmp_path / "x.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--trials", "100"], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and "--trials 100" in proc.stderr and "overlap" in proc.stderr
    assert not out.exists()


def test_search_draws_its_own_controller_noise(monkeypatch):
    """The baselines' search and the evaluation share no controller-noise seed (model_free_gaussian,
    the one tuned controller that draws noise, was tuned on the evaluation's own stream)."""
    import argparse

    b = _script()
    seen = {"search": set(), "evaluate": set()}
    real = b.rollouts

    def fake_search(make, grid, env, n, seed, controller_seed, rounds=2):
        seen["search"].add(controller_seed)
        return {k: float(v[len(v) // 2]) for k, v in grid.items()}, 0.0, 1

    def spy(controller, env, n, seed, controller_seed):
        seen["evaluate"].add(controller_seed)
        return real(controller, env, n, seed, controller_seed)

    monkeypatch.setattr(b, "search", fake_search)
    monkeypatch.setattr(b, "rollouts", spy)
    envs = {"reproduction": b.ViaPointEnv(via_points=b.DEFAULT_VIA_POINTS),
            "combination": b.ViaPointEnv(via_points=tuple(b.DEFAULT_VIA_POINTS) + tuple(b.COMBINATION_VIA_POINTS))}
    lqrs = {k: b.LQRDemonstrator(e) for k, e in envs.items()}
    args = argparse.Namespace(seed=3, demos=20, reproductions=2, tuning_rollouts=2, trials=2)
    res = b.run_trial(1, args, envs, lqrs, log=lambda msg: None)
    assert seen["search"] == {3 + b.SEED_OFFSETS["tuning_controller"] + 1}
    assert seen["evaluate"] == {3 + b.SEED_OFFSETS["controller"] + 1}
    assert set(res["tuned"]["reproduction"]) == {"model_free_gaussian", "dmp", "inv_cov", "inv_cov_no_feedforward"}
