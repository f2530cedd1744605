#!/usr/bin/env python
"""What passing ``episode_start`` at the wrong step costs, in gymnasium's vector envs.

``ProMPPolicy.predict`` restarts an environment's clock where ``episode_start`` is true; it
must be true for the *first observation* of an episode.  SB3's ``VecEnv`` and gymnasium's
vector envs in ``AutoresetMode.SAME_STEP`` return that observation with the done flag, so the
done flags are ``episode_start`` at once.  Gymnasium's default, ``AutoresetMode.NEXT_STEP``,
returns the terminal observation with the done flag and the reset observation at the next
step (ignoring that step's action), so the flags must be passed one step late.  This script runs
the shipped policies of the model-based and the model-free via-point task in a gymnasium
``SyncVectorEnv`` of ``--n-envs`` environments (reset seed ``--seed``, then the envs' own
autoresets; the policy's controller seed ``--seed``) in three patterns, ``--episodes`` episodes
each, and counts the successes:

* ``same_step``: ``SAME_STEP`` autoreset, ``episode_start = terminated | truncated``;
* ``next_step_late``: ``NEXT_STEP``, the flags one step late (the documented pattern);
* ``next_step_at_once``: ``NEXT_STEP``, the flags at once (the mistake): every episode after
  each env's first runs one step ahead of its primitive.

Usage::

    python scripts/diagnose_vector_autoreset.py --json OUT [--episodes 100] [--n-envs 2] [--seed 0]

The numbers are quoted in ``ProMPPolicy``'s docstring (``promp_gym/policy.py``) and the README.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gymnasium as gym  # noqa: E402

from promp_gym.files import atomic_write_json  # noqa: E402
from promp_gym.policy import ProMPPolicy  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
TASKS = ("ViaPoint-v0", "QuadLinkViaPoint-v1")
PATTERNS = ("same_step", "next_step_late", "next_step_at_once")


def run(task: str, pattern: str, episodes: int, n_envs: int, seed: int) -> list:
    """Success of the first ``episodes`` episodes that end, shipped policy of ``task`` in ``pattern``."""
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    mode = gym.vector.AutoresetMode.SAME_STEP if pattern == "same_step" else gym.vector.AutoresetMode.NEXT_STEP
    policy = ProMPPolicy.load(os.path.join(ROOT, "policies", f"{task}.npz"), seed=seed)
    envs = gym.make_vec(f"promp_gym/{task}", num_envs=n_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode})
    successes = []
    try:
        obs, _ = envs.reset(seed=seed)
        state, start, last_done = None, np.ones(n_envs, dtype=bool), np.zeros(n_envs, dtype=bool)
        while len(successes) < episodes:
            actions, state = policy.predict(obs, state=state, episode_start=start)
            obs, _, terminated, truncated, info = envs.step(actions)
            done = terminated | truncated
            if pattern == "next_step_late":
                start, last_done = last_done, done
            else:
                start = done
            # SAME_STEP moves the ended episodes' infos to info["final_info"]
            ended = info["final_info"] if mode == gym.vector.AutoresetMode.SAME_STEP and done.any() else info
            successes += [bool(ended["is_success"][i]) for i in np.flatnonzero(done)]
    finally:
        envs.close()
    return successes[:episodes]


def measure(episodes: int, n_envs: int, seed: int) -> dict:
    rows = {}
    for task in TASKS:
        rows[task] = {p: float(np.mean(run(task, p, episodes, n_envs, seed))) for p in PATTERNS}
    return {"episodes": episodes, "n_envs": n_envs, "seed": seed, "policies": {t: f"policies/{t}.npz" for t in TASKS},
            "success": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="output file")
    ap.add_argument("--episodes", type=int, default=100, help="episodes per task and pattern (100)")
    ap.add_argument("--n-envs", type=int, default=2, help="environments of the vector env (2)")
    ap.add_argument("--seed", type=int, default=0, help="reset and controller seed (0)")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.n_envs < 1:
        ap.error(f"--episodes and --n-envs must be positive integers, got {args.episodes} and {args.n_envs}")
    t0 = time.perf_counter()
    out = measure(args.episodes, args.n_envs, args.seed)
    out["wall_time_s"] = time.perf_counter() - t0
    for task, row in out["success"].items():
        print(f"{task}: " + ", ".join(f"{p} {100 * v:.0f} %" for p, v in row.items()))
    atomic_write_json(args.json, out, indent=2)
    print(f"-> {args.json} ({out['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
