"""scripts/diagnose_ee_reading.py (the planar-arm tasks' v1 bump): arguments, and a tiny run."""
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "diagnose_ee_reading.py")


def test_rejects_a_non_positive_episode_count(tmp_path):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--episodes", "0"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and "--episodes" in proc.stderr


def test_the_v0_reading_is_measurably_off(tmp_path):
    """Three episodes: v0's site_xpos reading lags the observed joint angles by millimetres (v1 is
    the forward kinematics of those angles, so the gap is all v0's)."""
    out = tmp_path / "ee.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--episodes", "3"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert r["episodes"] == 3 and 1.0 < r["gap_mm_mean"] <= r["gap_mm_max"] < 50.0
    assert 0.0 <= r["success_v0_reading"] <= 1.0 and 0.0 <= r["success_v1_reading"] <= 1.0
    assert 0 <= r["episodes_changing_verdict"] <= 3
