"""scripts/diagnose_quad_link_spread.py: arguments, and a small run that shows the diagnosis."""
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "diagnose_quad_link_spread.py")


def test_rejects_too_few_episodes(tmp_path):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--episodes", "1"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and "--episodes" in proc.stderr


def test_the_correction_contracts_the_joint_spread(tmp_path):
    """30 episodes per row (seed 1000, 5 s): with the correction off the joint spread is at least 1.25
    times the default's on every joint, and the correction fraction falls as alpha rises.
    Measured: spread 0.56-0.65 (default) vs 0.84-1.11 (off), ratio 1.35-1.7; correction 3.5 % at
    alpha 8, 0.4 % at alpha 50.  The default also succeeds more often (93 % vs 57 %)."""
    out = tmp_path / "spread.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--episodes", "30"],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(out.read_text())["rows"]
    default, off = rows["alpha_8"], rows["no_correction"]
    ratio = np.array(off["joint_spread_ratio"]) / np.array(default["joint_spread_ratio"])
    assert ratio.min() >= 1.25, ratio
    assert rows["alpha_8"]["correction_fraction"] > rows["alpha_50"]["correction_fraction"]
    assert default["success_rate"] > off["success_rate"]
    assert rows["demonstrator"]["success_rate"] >= 0.9
    assert len(rows["demonstrations"]["ee_spread_mm_at_via_points"]) == 2
