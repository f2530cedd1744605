"""scripts/bench_speed.py: its --quick smoke run (about 5 s) writes every measurement and its checks."""
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "bench_speed.py")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}


def test_quick_run_writes_every_measurement(tmp_path):
    out = tmp_path / "speed.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--quick"], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env=ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    s = data["settings"]
    assert s["quick"] and s["repeats"] == 3 and (s["n_dof"], s["n_basis"], s["n_demos"], s["n_steps"]) == (7, 15, 20, 1000)
    pg = data["promp_gym"]
    for key in ("fit", "condition", "controller_gains", "controller_step", "controller_step_with_rng",
                "controller_step_deterministic"):
        e = pg[key]
        assert e["repeats"] == 3 and e["number"] >= 1 and 0 < e["min_s"] <= e["median_s"], key
        assert e["median_ms"] == e["median_s"] * 1e3 and e["median_us"] == e["median_s"] * 1e6, key
    # the timed calls compute the right thing: the fitted mean follows the demonstrations' mean, the
    # conditioned mean passes the via-point within its 1 cm std, the controller covers the horizon
    checks = pg["checks"]
    assert checks["fit_mean_rmse_vs_demo_mean"] < 0.01 and checks["condition_max_abs_error"] < 0.01
    assert checks["controller_horizon"] == 999 and checks["controller_injects_noise"]
    assert checks["controller_action_finite"]
    assert set(data["targets"]) == {"conditioning_ms<=0.1", "fit_faster_than_mp", "controller_step_us<=25"}
    assert data["target_values"]["conditioning_ms"] == pg["condition"]["median_ms"]
    mp = data["movement_primitives"]
    if mp["available"]:
        assert "skipped" in mp["fit_imitate"]                     # --quick skips the EM fit
        assert data["target_values"]["fit_mp_fastest_ms"] == mp["fit_ridge"]["median_ms"]
        assert np.isfinite(mp["checks"]["condition_max_abs_error"])
    else:
        assert data["targets"]["fit_faster_than_mp"] is None
    assert "controller step act(y, t)" in proc.stdout and "wrote" in proc.stdout


def test_rejects_zero_repeats(tmp_path):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--repeats", "0"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT, env=ENV)
    assert proc.returncode == 2 and "--repeats" in proc.stderr and not (tmp_path / "x.json").exists()
