"""scripts/pilot_train.py (the pilot of a model-free task's ``train`` settings): arguments, and quick runs."""
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "pilot_train.py")


def _run(*args, timeout=300):
    return subprocess.run([sys.executable, SCRIPT, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_rejects_a_non_positive_worker_count_and_a_task_without_pilot_settings(tmp_path):
    proc = _run("QuadLinkViaPoint-v1", "--json", str(tmp_path / "x.json"), "--n-envs", "0", timeout=120)
    assert proc.returncode != 0 and "--n-envs" in proc.stderr and not (tmp_path / "x.json").exists()
    proc = _run("ViaPoint-v0", "--json", str(tmp_path / "x.json"), timeout=120)   # no n_components in its train
    assert proc.returncode != 0 and "n_components" in proc.stderr and not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("task, n_principal, check", [
    ("QuadLinkViaPoint-v1", 29, lambda kw: kw["via_weight"] == 1e5),
    ("BoxPushing-v1", 57, lambda kw: kw == {"box_mass": 4.0, "box_weight": 1e5, "path_weight": 1e5})])
def test_quick_run_records_both_search_spaces(tmp_path, task, n_principal, check):
    """Two runs of 20 episodes on the train settings' task: one in the principal directions, one in all
    whitened weights; each records its final success, its curve and how far its mean moved."""
    out = tmp_path / "pilot.json"
    proc = _run(task, "--json", str(out), "--quick", "--n-envs", "1")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert check(r["task_env_kwargs"]) and r["quick"] and r["env_id"] == f"promp_gym/{task}"
    assert [(x["algorithm"], x["n_components"]) for x in r["runs"]] == [("cmaes", n_principal), ("reps", None)]
    for run in r["runs"]:
        assert run["episodes_used"] >= 20 and 0.0 <= run["final_success"] <= 1.0
        assert run["mean_offset_whitened"] > 0 and run["curve"][-1][0] == run["episodes_used"]
