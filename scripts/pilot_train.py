#!/usr/bin/env python
"""The pilot behind a model-free task's ``TASKS[...]["train"]`` settings (``promp-gym train TASK``).

The shipped primitive of ``TASK`` (``policies/<Task>.npz``, demonstration seed 0; the measurements
in the README use demonstration seeds 100000-500000, which share no demonstration with it) runs on
the task of ``TASKS``' ``train`` settings and is refined by :func:`promp_gym.rl.refine` with each
optimiser's defaults (CMA-ES, REPS, PoWER), refinement seed 1, 1000 episodes, in the
``n_components`` principal directions of the ``train`` settings and in all whitened weights.  Per
run: the success of the refined policy on 100 episodes (``evaluate``, seed 123, the same episodes
for all), its in-training curve (50 evaluation episodes every 10 iterations) and how far its mean
moved (``mean_offset_whitened``).

* ``QuadLinkViaPoint-v1`` (the second via-point moved 6 cm up, via-point weight 1e5; 29 principal
  directions, the rank of 30 demonstrations, against all 160):
  ``python scripts/pilot_train.py QuadLinkViaPoint-v1 --json scripts/results/train_quad_link/pilot.json``
  (about 2.5 min with 2 workers).
* ``BoxPushing-v1`` (the mixture of three primitives, a 4 kg box instead of the demonstrated 1 kg,
  box and path weights 1e5; 57 principal directions, three primitives of rank 19, against all 900):
  ``python scripts/pilot_train.py BoxPushing-v1 --json scripts/results/train_box_pushing/pilot.json``
  (about 11 min).  The two earlier pilots (``TASKS``' comment), with the env's weights (box 10,
  path 0) and with the box weight alone raised: ``--env-kwargs '{"box_mass": 4.0}' --json
  scripts/results/train_box_pushing/pilot_box_weight10.json`` and ``--env-kwargs '{"box_mass": 4.0,
  "box_weight": 1e5}' --json scripts/results/train_box_pushing/pilot_box_weight1e5.json``.

``--quick``: 2 runs of 20 episodes (smoke test).
"""
import argparse
import json
import os
import time

from promp_gym.files import atomic_write_json
from promp_gym.evaluation import evaluate
from promp_gym.pipelines import _one_blas_thread
from promp_gym.policy import ProMPPolicy
from promp_gym.rl import refine
from promp_gym.tasks import TASKS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("task", help="a task with a shipped model-free policy and train settings, e.g. BoxPushing-v1")
    ap.add_argument("--json", required=True, metavar="OUT", help="write the runs here")
    ap.add_argument("--n-envs", type=int, default=2, help="worker processes (default 2; the numbers do not depend on it)")
    ap.add_argument("--quick", action="store_true", help="two runs of 20 episodes, 5 evaluation episodes")
    ap.add_argument("--env-kwargs", type=json.loads, metavar="JSON",
                    help="the task's arguments instead of the train settings' (e.g. '{\"box_mass\": 4.0}')")
    args = ap.parse_args(argv)
    if args.n_envs < 1:
        ap.error(f"--n-envs must be a positive integer, got {args.n_envs}")
    env_id = args.task if args.task.startswith("promp_gym/") else f"promp_gym/{args.task}"
    cfg = TASKS.get(env_id, {}).get("train", {})
    shipped_path = os.path.join(ROOT, "policies", env_id.split("/", 1)[1] + ".npz")
    if "n_components" not in cfg or not os.path.exists(shipped_path):
        ap.error(f"{args.task}: the pilot needs a shipped policy ({shipped_path}) and train settings with "
                 f"n_components in TASKS[{env_id!r}]")
    shipped = ProMPPolicy.load(shipped_path)
    task = cfg.get("env_kwargs", {}) if args.env_kwargs is None else args.env_kwargs
    if not isinstance(task, dict):
        ap.error(f"--env-kwargs must be a JSON object, got {task!r}")
    policy = ProMPPolicy(shipped.promp, env_id, controller=shipped.controller_name, env_kwargs=task, seed=0,
                         **shipped.controller_kwargs)
    n_principal = int(cfg["n_components"])
    episodes, eval_episodes, final_episodes = (20, 5, 5) if args.quick else (1000, 50, 100)
    grid = [(n_principal, "cmaes"), (None, "reps")] if args.quick else \
        [(n, a) for n in (n_principal, None) for a in ("cmaes", "reps", "power")]
    runs = _one_blas_thread(_runs)(policy, grid, episodes, eval_episodes, final_episodes, args.n_envs)
    imitation = evaluate(policy, n_episodes=final_episodes, seed=123)
    out = {"env_id": env_id, "task_env_kwargs": task, "demo_seed": 0, "refinement_seed": 1, "episodes": episodes,
           "final_eval": {"episodes": final_episodes, "seed": 123}, "imitation_success": imitation["success_rate"],
           "runs": runs, "quick": bool(args.quick), "blas_threads": 1}
    atomic_write_json(args.json, out, indent=1, default=list)
    print(f"imitation {100 * imitation['success_rate']:.0f} %")
    return out


def _runs(policy, grid, episodes, eval_episodes, final_episodes, n_envs):
    """The refinements of ``grid``, BLAS on one thread as in ``promp-gym train`` (with the BLAS default of
    two threads the quad-link PoWER run in all 160 directions ended at 44 % instead of 42 %)."""
    runs = []
    for n_components, algorithm in grid:
        t0 = time.perf_counter()
        res = refine(policy, algorithm=algorithm, episodes=episodes, n_envs=n_envs, seed=1, progress=False,
                     eval_every=10, eval_episodes=eval_episodes, n_components=n_components)
        final = evaluate(res.policy, n_episodes=final_episodes, seed=123)
        runs.append({"algorithm": algorithm, "n_components": n_components,
                     "episodes_used": res.provenance["episodes_used"], "final_success": final["success_rate"],
                     "final_correction_fraction": final.get("correction_fraction"),
                     "mean_offset_whitened": res.provenance["mean_offset_whitened"],
                     "curve": [(c["episodes"], c["eval_success"]) for c in res.curve if c["eval_success"] is not None],
                     "wall_time_s": time.perf_counter() - t0})
        r = runs[-1]
        print(f"{algorithm:6s} {'all' if n_components is None else n_components:>4} directions: "
              f"{100 * r['final_success']:.0f} % after {r['episodes_used']} episodes, mean moved "
              f"{r['mean_offset_whitened']:.1f} whitened units")
    return runs


if __name__ == "__main__":
    main()
