"""scripts/pilot_train_quad_link.py (the pilot of the quad-link ``train`` settings): arguments, and a quick run."""
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "pilot_train_quad_link.py")


def test_rejects_a_non_positive_worker_count(tmp_path):
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(tmp_path / "x.json"), "--n-envs", "0"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode != 0 and "--n-envs" in proc.stderr and not (tmp_path / "x.json").exists()


def test_quick_run_records_both_search_spaces(tmp_path):
    """Two runs of 20 episodes on the moved task: one in the 29 principal directions, one in all 160
    whitened weights; each records its final success, its curve and how far its mean moved."""
    out = tmp_path / "pilot.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--quick", "--n-envs", "1"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert r["task_env_kwargs"]["via_weight"] == 1e5 and r["quick"]
    assert [(x["algorithm"], x["n_components"]) for x in r["runs"]] == [("cmaes", 29), ("reps", None)]
    for run in r["runs"]:
        assert run["episodes_used"] >= 20 and 0.0 <= run["final_success"] <= 1.0
        assert run["mean_offset_whitened"] > 0 and run["curve"][-1][0] == run["episodes_used"]
