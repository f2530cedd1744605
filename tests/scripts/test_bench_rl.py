"""scripts/bench_rl.py (issue 3, acceptance 2 and 5): the --quick run's JSON layout and numbers,
and the summary logic (median with "not reached", the 10x check) on synthetic results."""
import json
import math
import os
import subprocess
import sys

import pytest

from _script import load as _load

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "bench_rl.py")


def _load_script():
    return _load("bench_rl")


bench = _load_script()


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_rl") / "bench_rl.json"
    proc = subprocess.run([sys.executable, SCRIPT, "--json", str(out), "--quick"], capture_output=True, text=True,
                          timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stdout


def test_quick_run_layout(quick):
    data, stdout = quick
    assert data["complete"] is True
    settings = data["settings"]
    assert settings["quick"] and settings["seeds"] == [1] and settings["episodes"] == 100
    assert settings["pilot_seed"] == 0 and 0 not in settings["seeds"]
    assert settings["step_based"]["a_max"] >= settings["step_based"]["largest_optimal_action"] > 0
    assert settings["wall_time_s"] > 0     # recorded; not asserted against a bound (shared, noisy machines)
    methods = data["summary"]["methods"]
    assert set(methods) == set(bench.METHODS)
    for name, m in methods.items():
        assert m["seeds"] == [1]
        assert m["uses_demonstrations"] == (name not in bench.FROM_SCRATCH)
        row = m["per_seed"]["1"]
        assert 0.0 <= row["final_success"] <= 1.0
        assert math.isfinite(row["final_return"]) and row["final_return"] < 0
        assert row["curve"], name
        for episodes, success, ret in row["curve"]:
            assert 0 < episodes <= row["episodes_used"] and 0.0 <= success <= 1.0 and math.isfinite(ret)
        if row["episodes_to_95"] is not None:
            assert 0 < row["episodes_to_95"] <= row["episodes_used"]
        if name.split("-")[0] in bench.ALGOS:
            assert row["resolution_episodes"] <= bench.RESOLUTION
        if name == "ppo-weights":        # evaluated after every PPO update of one batch
            assert row["resolution_episodes"] == row["batch_size"] and row["eval_every"] == 1
        if not name.startswith("sb3-"):
            assert row["eval_episodes"] == 100
            assert row["episodes_used"] >= 100
        if name.split("-")[0] in bench.ALGOS:
            assert row["final_eval_seeds_disjoint"]
    assert "10x check" in stdout and "wall time" in stdout


def test_quick_run_numbers_are_sane(quick):
    data, _ = quick
    s = data["summary"]
    imitation = s["imitation"]["per_seed"]["1"]
    # the harder setting: the imitation of the biased demonstrations fails most of the time
    assert imitation["success"] <= 0.60 and s["imitation"]["at_most_60_percent"]
    m = s["methods"]
    # 100 episodes of refinement from the imitation already help (seeded, so deterministic)
    assert m["power-imitation"]["median"]["final_success"] > imitation["success"]
    assert m["cmaes-imitation"]["median"]["final_success"] > imitation["success"]
    # without demonstrations 100 episodes (10,000 steps for SB3: far less here) get nowhere near 95%
    for name in bench.FROM_SCRATCH:
        assert m[name]["median"]["final_success"] < 0.5
    for key in ("demonstration_free", "with_start_random_as_scratch"):
        check = s["check_10x"][key]
        assert set(check["per_method"]) == set(bench.IMITATION_INIT)
    speed = data["speed"]
    assert speed["identical_numbers"] is True
    for n in (1, 2):
        assert speed[f"n_envs_{n}"]["seconds_per_1000_episodes"] > 0


def _row(method, seed, e95, success=0.5, ret=-1e5):
    return {"method": method, "seed": seed, "episodes_to_95": e95, "final_success": success, "final_return": ret,
            "resolution_episodes": 40}


def test_median_counts_not_reached_as_beyond_the_budget():
    assert bench._median_episodes([40, 60, None]) == 60
    assert bench._median_episodes([40, None, None]) is None
    assert bench._median_episodes([40, None]) is None  # the mean of 40 and "beyond": not a number of episodes
    assert bench.first_reaching([(20, 0.5, -1), (40, 0.96, -1), (60, 0.9, -1)]) == 40
    assert bench.first_reaching([(20, 0.5, -1)]) is None


def test_ten_fold_check_with_and_without_a_from_scratch_method_reaching_the_target():
    results = {f"power-imitation/{s}": _row("power-imitation", s, e) for s, e in ((1, 40), (2, 80), (3, 60))}
    results.update({f"sb3-ppo/{s}": _row("sb3-ppo", s, None) for s in (1, 2, 3)})
    results.update({f"power-random/{s}": _row("power-random", s, e) for s, e in ((1, 120), (2, 200), (3, None))})
    checks = bench.summarise(results, 1000)["check_10x"]
    free = checks["demonstration_free"]
    assert free["best_from_scratch"] is None
    v = free["per_method"]["power-imitation"]
    assert v["lower_bound"] and v["ratio"] == pytest.approx(1000 / 60) and v["holds"]
    assert "> 1000 / 60" in v["statement"]
    with_random = checks["with_start_random_as_scratch"]
    assert with_random["best_from_scratch"] == "power-random"
    v = with_random["per_method"]["power-imitation"]
    assert not v["lower_bound"] and v["ratio"] == pytest.approx(200 / 60) and not v["holds"]
