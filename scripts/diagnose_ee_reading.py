#!/usr/bin/env python
"""How far off was v0's end-effector reading?  (the v1 bump of the planar-arm tasks)

``BoxPushing-v0`` and ``QuadLinkViaPoint-v0`` read the end-effector position from MuJoCo's
``data.site_xpos`` after ``mj_step``, which computes positions *before* it integrates: the
position one 2-ms physics substep before the observed joint angles.  v1 computes it from the
observed joint angles (``PlanarArmEnv.ee_position``).  This script measures the difference on
``--episodes`` episodes of the shipped quad-link policy (``policies/QuadLinkViaPoint-v1.npz``;
reset seeds ``10000 + i``, controller seed ``--seed``): at every step the distance between the
v0 reading (``site_xpos``) and the v1 one, and at the end of each episode the success test
(both via-points within the env's tolerance) under each reading.

Usage::

    python scripts/diagnose_ee_reading.py --json OUT [--episodes 100] [--seed 0]

Measured (100 episodes, seed 0): the v0 reading was 6.2 mm off on average and 11.2 mm at most;
success 95 % with the v0 reading, 98 % with v1's, 5 episodes changing their verdict.  The
numbers are in the env docstrings' version history and the README.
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
ENV_ID = "promp_gym/QuadLinkViaPoint-v1"
POLICY = os.path.join(ROOT, "policies", "QuadLinkViaPoint-v1.npz")


def measure(episodes: int, seed: int) -> dict:
    policy = ProMPPolicy.load(POLICY, seed=seed)
    env = gym.make(ENV_ID)
    base = env.unwrapped
    site = base.model.site("ee").id
    gaps, v0_ok, v1_ok = [], [], []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=10_000 + i)
            state, done = None, False
            v0_err = np.full(len(base.via_steps), np.nan)
            while not done:
                act, state = policy.predict(obs, state=state)
                obs, _, term, trunc, info = env.step(act)
                done = term or trunc
                stale = base.data.site_xpos[site][[0, 2]]
                gaps.append(float(np.linalg.norm(stale - info["ee_position"])))
                for k in np.flatnonzero(base.via_steps == base._t):
                    v0_err[k] = float(np.linalg.norm(stale - base.via_targets[k]))
            v1_ok.append(bool(info["is_success"]))
            v0_ok.append(bool(np.all(v0_err <= base.tolerance)) and not info.get("sim_unstable", False))
    finally:
        env.close()
    gaps = np.array(gaps)
    v0_ok, v1_ok = np.array(v0_ok), np.array(v1_ok)
    return {"env_id": ENV_ID, "policy": os.path.relpath(POLICY, ROOT), "episodes": episodes, "seed": seed,
            "reset_seeds": "10000 + i", "gap_mm_mean": 1000 * float(gaps.mean()), "gap_mm_max": 1000 * float(gaps.max()),
            "success_v0_reading": float(v0_ok.mean()), "success_v1_reading": float(v1_ok.mean()),
            "episodes_changing_verdict": int(np.sum(v0_ok != v1_ok)), "tolerance_m": float(base.tolerance)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="output file")
    ap.add_argument("--episodes", type=int, default=100, help="episodes of the shipped quad-link policy (100)")
    ap.add_argument("--seed", type=int, default=0, help="controller seed (0)")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be a positive integer, got {args.episodes}")
    t0 = time.perf_counter()
    out = measure(args.episodes, args.seed)
    out["wall_time_s"] = time.perf_counter() - t0
    print(f"{out['episodes']} episodes of {out['policy']}: the v0 reading was {out['gap_mm_mean']:.1f} mm off on "
          f"average, {out['gap_mm_max']:.1f} mm at most; success {100 * out['success_v0_reading']:.0f} % (v0 reading) "
          f"vs {100 * out['success_v1_reading']:.0f} % (v1), {out['episodes_changing_verdict']} episodes changing")
    atomic_write_json(args.json, out, indent=2)
    print(f"-> {args.json} ({out['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
