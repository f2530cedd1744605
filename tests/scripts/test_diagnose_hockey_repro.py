"""scripts/diagnose_hockey_repro.py (issue 5, acceptance 1 diagnosis): arguments, and (slow) a tiny run."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "diagnose_hockey_repro.py")
ROWS = ("demos", "promp_tracked", "controller", "controller_deterministic", "controller_promp_start")


@pytest.mark.parametrize("args, name", [(["--n", "1"], "--n"), (["--t-check", "0"], "--t-check"),
                                        (["--regularization", "0", "1e-3"], "--regularization")])
def test_rejects_bad_arguments(tmp_path, args, name):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), *args],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and name in proc.stderr


@pytest.mark.slow
def test_tiny_run_writes_every_row(tmp_path):
    out = tmp_path / "diag.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--n", "2", "--model-rollouts", "20",
                           "--t-check", "100"], capture_output=True, text=True, timeout=600, cwd=ROOT,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    for name, key in (("distance", "distance_cost"), ("angle", "angle_cost")):
        rows = data["sets"][name]
        for r in ROWS:
            assert np.isfinite(rows[r][key]) and rows[r][key] >= 0, (name, r)
        for r in ROWS[1:]:
            assert rows[r]["cost_ratio"] == pytest.approx(rows[r][key] / rows["demos"][key])
        for start in ("promp", "env_reset"):
            m = rows["model_plant"][start]
            assert len(m["q_std_ratio"]) == 7 and len(m["eigen_variance_ratio_smallest_first"]) == 14
            assert all(v > 0 for v in m["q_std_ratio"])
        assert rows["injected_noise_std_rad_s2"]["max"] >= rows["injected_noise_std_rad_s2"]["median"] > 0
