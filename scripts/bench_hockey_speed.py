#!/usr/bin/env python
"""Speed of promp_gym/Hockey-v0: environment steps per second with the arm and the puck.

Measured (wall clock, ``time.perf_counter``), each over ``--episodes`` episodes seeded 0, 1, ...:

zero_action     ``env.step(zeros)`` for the whole movement (the arm holds its start posture;
                the puck is never hit, so the final step settles at once): the cost of one
                1-ms control step -- computed torques by ``mj_inverse`` on a scratch
                ``MjData``, one ``mj_step``, the observation dict and the info.
strike          the demonstrator's strikes (``act`` + ``step``): ``steps_per_s`` counts the
                agent's steps, ``physics_steps_per_s`` also the physics steps the final step
                simulates while the puck slides to rest (``settle_time / dt``).
raw_mj_step     ``mujoco.mj_step`` on the env's model alone, no control: MuJoCo's ceiling.
arm_control_step, arm_raw_mj_step
                the bare arm of ``promp_gym.robots.panda`` (no stick, no puck): one
                ``InverseDynamics.torques`` + ``mj_step`` holding the home posture, and
                ``mj_step`` alone (the speeds its module docstring quotes).

The issue's target is >= 2,000 steps/s on this machine with the arm and the puck.

Usage::

    OMP_NUM_THREADS=1 python scripts/bench_hockey_speed.py --json bench_hockey_speed.json [--episodes 3]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import mujoco
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from promp_gym.files import atomic_write_json  # noqa: E402
from promp_gym.robots import panda  # noqa: E402
from promp_gym.tasks.hockey.demonstrator import HockeyDemonstrator  # noqa: E402
from promp_gym.tasks.hockey.env import HockeyEnv  # noqa: E402


def bench(episodes: int) -> dict:
    env = HockeyEnv()
    zero = np.zeros(env.n_dof)
    steps, elapsed = 0, 0.0
    for ep in range(episodes):
        env.reset(seed=ep)
        t0 = time.perf_counter()
        for _ in range(env.horizon):
            env.step(zero)
        elapsed += time.perf_counter() - t0
        steps += env.horizon
    zero_action = {"steps": steps, "seconds": elapsed, "steps_per_s": steps / elapsed}

    demo = HockeyDemonstrator(env)
    steps, physics, elapsed, distances = 0, 0, 0.0, []
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        t0 = time.perf_counter()
        for t in range(env.horizon):
            obs, _, term, _, info = env.step(demo.act(obs, t))
        elapsed += time.perf_counter() - t0
        steps += env.horizon
        physics += env.horizon + int(round(info["settle_time"] / env.dt))
        distances.append(info["rest_distance"])
    strike = {"steps": steps, "physics_steps": physics, "seconds": elapsed, "steps_per_s": steps / elapsed,
              "physics_steps_per_s": physics / elapsed, "episodes_per_s": episodes / elapsed,
              "rest_distances": distances}

    env.reset(seed=0)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(env.model, env.data)
    raw = {"steps": n, "steps_per_s": n / (time.perf_counter() - t0)}
    env.close()

    arm = panda.panda_model()
    data = mujoco.MjData(arm)
    data.qpos[:] = panda.HOME_POSTURE
    mujoco.mj_forward(arm, data)
    ctrl = panda.InverseDynamics(arm)
    ctrl.reset(data)
    zero = np.zeros(panda.N_DOF)
    t0 = time.perf_counter()
    for _ in range(n):
        data.ctrl[:] = ctrl.torques(data, zero)
        mujoco.mj_step(arm, data)
    arm_control = {"steps": n, "steps_per_s": n / (time.perf_counter() - t0)}
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(arm, data)
    arm_raw = {"steps": n, "steps_per_s": n / (time.perf_counter() - t0)}
    return {"zero_action": zero_action, "strike": strike, "raw_mj_step": raw, "arm_control_step": arm_control,
            "arm_raw_mj_step": arm_raw}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT", help="write the results to this JSON file")
    ap.add_argument("--episodes", type=int, default=3, help="episodes per measurement (default 3)")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be a positive integer, got {args.episodes}")
    result = {"env_id": "promp_gym/Hockey-v0", "dt": 0.001, "target_steps_per_s": 2000,
              "machine": {"python": platform.python_version(), "mujoco": mujoco.__version__,
                          "processor": platform.processor() or platform.machine(),
                          "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
              **bench(args.episodes)}
    result["meets_target"] = bool(result["zero_action"]["steps_per_s"] >= 2000
                                  and result["strike"]["steps_per_s"] >= 2000)
    atomic_write_json(args.json, result, indent=2)
    print(json.dumps({k: result[k] for k in ("zero_action", "strike", "raw_mj_step", "arm_control_step",
                                             "arm_raw_mj_step", "meets_target")}, indent=2))
    return result


if __name__ == "__main__":
    main()
