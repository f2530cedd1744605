"""scripts/bench_hockey.py (issue 5, Fig. 2.12 / Table 2.4): its arguments, and (slow) a --quick run.

The experiments themselves are tested in process in tests/experiments/test_hockey_experiments.py.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from _script import load as _load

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


def _script():
    return _load("bench_hockey")


def _row(shots):
    """A ``stats`` row of hand-made shots ``(angle deg, distance m, success)``."""
    import promp_gym.experiments.hockey as hx

    return hx.stats([hx._shot_row({"rest_angle": a, "rest_distance": d, "is_success": ok, "n_torque_clipped": 0,
                                   "hit": True}) for a, d, ok in shots])


def test_checks_judge_each_set_by_its_own_cost():
    """``compute_checks`` on fixed rows: the distance set by ``(angle / 3 deg)^2``, the angle set by
    ``((d - 1.5) / 0.1)^2`` (swapping the two costs in ``cost_ratio`` changes every ratio below)."""
    b = _script()
    demos = {"distance": _row([(1.0, 1.0, True), (-2.0, 2.0, True)]),        # distance cost 5/18, angle cost 25
             "angle": _row([(10.0, 1.45, True), (-10.0, 1.6, True)])}       # angle cost 0.625, distance 100/9
    reps = {"distance": _row([(3.0, 1.5, False), (0.0, 1.6, False)]),       # distance cost 0.5, angle 0.5
            "angle": _row([(6.0, 1.5, False), (-6.0, 1.3, False)]),         # angle cost 2, distance 4
            "product": _row([(0.0, 1.5, True), (1.5, 1.55, True)]),
            "conditioned": _row([(0.0, 1.5, True), (0.0, 1.5, True), (0.0, 0.0, False), (0.0, 1.5, True)])}
    result = {"demonstrations": demos, "reproductions": reps, "teacher": {}, "diagnosis": {}}
    checks = b.compute_checks(result, seed=0, n_reproductions=2)
    assert checks["1_repro_over_demo_cost_distance_set"] == pytest.approx(0.5 / (5 / 18), rel=1e-12)   # 1.8
    assert checks["1_repro_over_demo_cost_angle_set"] == pytest.approx(2.0 / 0.625, rel=1e-12)         # 3.2
    assert b.cost_ratio(result, "distance", "distance", "angle_cost") == pytest.approx(0.5 / 25)       # not it
    assert not checks["1_within_10_percent"]
    assert checks["2_combination_costs"] == pytest.approx({"distance": 1.0, "angle": 6.0, "product": 0.25 / 2 + 0.125})
    assert checks["2_product_below_both"]
    assert checks["3_conditioned_success_rate"] == 0.75 and not checks["3_at_least_90_percent"]
    lo, hi = checks["1_ratio_95_interval_distance_set"]
    assert lo <= checks["1_repro_over_demo_cost_distance_set"] * 1.0001 and hi > 0
    assert "1_teacher_over_demo_cost" not in checks and "1_diagnosis_over_demo_cost" not in checks


def test_shipped_checks_recompute_from_their_resting_positions():
    """scripts/results/bench_hockey.json: every row's costs are those of its own scored resting
    positions, the checks' ratios follow from them (each set by its own cost), (f)'s success from its
    resting positions and target angles, and ``compute_checks`` reproduces the stored checks."""
    import promp_gym.experiments.hockey as hx

    b = _script()
    with open(os.path.join(ROOT, "scripts", "results", "bench_hockey.json")) as f:
        data = json.load(f)
    rows = {**{("demonstrations", k): v for k, v in data["demonstrations"].items()},
            **{("teacher", k): v for k, v in data["teacher"].items()},
            **{("reproductions", k): v for k, v in data["reproductions"].items()},
            **{("diagnosis", n, k): v for n, d in data["diagnosis"].items() for k, v in d.items()
               if k != "impact_speed"}}
    mean = {}
    for key, row in rows.items():
        pos = np.array(row["rest_positions"])[hx.scored_mask(row)]
        assert len(row["rest_positions"]) == row["episodes"] and row["unscored"] == 0, key
        mean[key] = {c: float(np.mean(v)) for c, v in hx.costs(pos[:, 0], pos[:, 1]).items()}
        for c in COSTS:
            assert row[c]["mean"] == pytest.approx(mean[key][c], rel=1e-12), (key, c)
    checks = data["checks"]
    own = {"distance": "distance_cost", "angle": "angle_cost"}
    for name, c in own.items():
        assert checks[f"1_repro_over_demo_cost_{name}_set"] == pytest.approx(
            mean[("reproductions", name)][c] / mean[("demonstrations", name)][c], rel=1e-12)
        assert checks["1_teacher_over_demo_cost"][name] == pytest.approx(
            mean[("teacher", name)][c] / mean[("demonstrations", name)][c], rel=1e-12)
        for diag_row, ratio in checks["1_diagnosis_over_demo_cost"][name].items():
            assert ratio == pytest.approx(mean[("diagnosis", name, diag_row)][c] / mean[("demonstrations", name)][c],
                                          rel=1e-12)
    assert checks["2_combination_costs"] == pytest.approx(
        {k: mean[("reproductions", k)]["combination_cost"] for k in ("distance", "angle", "product")}, rel=1e-12)
    for key, check in (("conditioned", "3_conditioned_success_rate"),
                       ("conditioned_deterministic", "3_conditioned_deterministic_success_rate")):
        rep = data["reproductions"][key]
        pos, target = np.array(rep["rest_positions"]), np.array(rep["target_angles"])
        ok = (np.abs(pos[:, 0] - target) <= hx.ANGLE_SCALE) & (np.abs(pos[:, 1] - hx.ANGLE_SET_DISTANCE)
                                                                <= hx.DISTANCE_SCALE)
        assert checks[check] == pytest.approx(np.mean(ok)) == rep["success_rate"], key
    again = b.compute_checks(data, seed=data["settings"]["seed"], n_reproductions=data["settings"]["episodes"])
    # the same floats through the same arithmetic (the JSON round-trips them exactly)
    assert json.loads(json.dumps(again)) == checks
