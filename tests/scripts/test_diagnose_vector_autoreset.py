"""scripts/diagnose_vector_autoreset.py (ProMPPolicy in gymnasium vector envs): a small run."""
import json

import pytest
from _script import load

diag = load("diagnose_vector_autoreset")


def test_the_right_patterns_succeed_and_the_wrong_one_loses_episodes(tmp_path):
    """20 episodes of the shipped quad-link policy in 2 envs, seed 0: the two right patterns succeed in
    19 each (the next-step one draws the policy's noise for the ignored action too, so its episodes are
    not the same-step ones: only the counts are compared), the flags at once in 7 (34 % against 99 %
    over 100); the bars leave a margin of 1 and 7 episodes."""
    same = diag.run("QuadLinkViaPoint-v1", "same_step", 20, 2, 0)
    late = diag.run("QuadLinkViaPoint-v1", "next_step_late", 20, 2, 0)
    at_once = diag.run("QuadLinkViaPoint-v1", "next_step_at_once", 20, 2, 0)
    assert len(same) == len(late) == len(at_once) == 20
    assert sum(same) >= 18 and sum(late) >= 18 and sum(at_once) <= 14
    with pytest.raises(ValueError, match="pattern"):
        diag.run("QuadLinkViaPoint-v1", "at_once", 2, 2, 0)


def test_main_writes_the_json_it_prints(tmp_path):
    out = tmp_path / "v.json"
    assert diag.main(["--json", str(out), "--episodes", "2", "--n-envs", "1"]) == 0
    r = json.loads(out.read_text())
    assert r["episodes"] == 2 and set(r["success"]) == {"ViaPoint-v0", "QuadLinkViaPoint-v1"}
    assert all(set(row) == set(diag.PATTERNS) for row in r["success"].values())
    with pytest.raises(SystemExit):
        diag.main(["--json", str(out), "--episodes", "0"])
