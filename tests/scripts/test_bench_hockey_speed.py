"""Smoke test of scripts/bench_hockey_speed.py: one episode per measurement, every number written."""
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "bench_hockey_speed.py")


def test_writes_steps_per_second(tmp_path):
    out = tmp_path / "speed.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--episodes", "1"], capture_output=True,
                          text=True, timeout=300, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["zero_action"]["steps"] == 1000 and data["strike"]["steps"] == 1000
    for part in ("zero_action", "strike", "raw_mj_step", "arm_control_step", "arm_raw_mj_step"):
        assert data[part]["steps_per_s"] > 0
    # the strike's final step simulates the puck's slide: more physics steps than agent steps
    assert data["strike"]["physics_steps"] > data["strike"]["steps"]
    assert data["strike"]["rest_distances"][0] > 0.5 and isinstance(data["meets_target"], bool)


def test_rejects_bad_episode_count(tmp_path):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--episodes", "0"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and "--episodes" in proc.stderr
