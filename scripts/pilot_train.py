#!/usr/bin/env python
"""The pilot behind ``TASKS["promp_gym/QuadLinkViaPoint-v1"]["train"]`` (``promp-gym train QuadLinkViaPoint-v1``).

The shipped quad-link primitive (``policies/QuadLinkViaPoint-v1.npz``, demonstration seed 0; the
measurement in the README uses demonstration seeds 1-5) runs on the task of ``TASKS``' ``train``
settings (the second via-point moved 6 cm up, via-point weight 1e5) and is refined by
:func:`promp_gym.rl.refine` with each optimiser's defaults, refinement seed 1, 1000 episodes, in
the 29 principal directions of ``Sigma_w`` (its rank: 30 demonstrations) and in all 160 whitened
weights.  Per run: the success of the refined policy on 100 episodes (``evaluate``, seed 123, the
same episodes for all), its in-training curve (50 evaluation episodes every 10 iterations) and
how far its mean moved (``mean_offset_whitened``).

Usage: ``python scripts/pilot_train_quad_link.py --json scripts/results/train_quad_link/pilot.json``
(about 3 min with 2 workers); ``--quick``: 2 runs of 20 episodes (smoke test).
"""
import argparse
import json
import os
import time

from promp_gym.evaluation import evaluate
from promp_gym.policy import ProMPPolicy
from promp_gym.rl import refine
from promp_gym.tasks import TASKS

ENV_ID = "promp_gym/QuadLinkViaPoint-v1"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT", help="write the runs here")
    ap.add_argument("--n-envs", type=int, default=2, help="worker processes (default 2; the numbers do not depend on it)")
    ap.add_argument("--quick", action="store_true", help="two runs of 20 episodes, 5 evaluation episodes")
    args = ap.parse_args(argv)
    if args.n_envs < 1:
        ap.error(f"--n-envs must be a positive integer, got {args.n_envs}")
    shipped = ProMPPolicy.load(os.path.join(ROOT, "policies", "QuadLinkViaPoint-v1.npz"))
    task = TASKS[ENV_ID]["train"]["env_kwargs"]
    policy = ProMPPolicy(shipped.promp, ENV_ID, controller="model_free", env_kwargs=task, seed=0,
                         **shipped.controller_kwargs)
    episodes, eval_episodes, final_episodes = (20, 5, 5) if args.quick else (1000, 50, 100)
    grid = [(29, "cmaes"), (None, "reps")] if args.quick else \
        [(n, a) for n in (29, None) for a in ("cmaes", "reps", "power")]
    runs = []
    for n_components, algorithm in grid:
        t0 = time.perf_counter()
        res = refine(policy, algorithm=algorithm, episodes=episodes, n_envs=args.n_envs, seed=1, progress=False,
                     eval_every=10, eval_episodes=eval_episodes, n_components=n_components)
        final = evaluate(res.policy, n_episodes=final_episodes, seed=123)
        runs.append({"algorithm": algorithm, "n_components": n_components,
                     "episodes_used": res.provenance["episodes_used"], "final_success": final["success_rate"],
                     "final_correction_fraction": final.get("correction_fraction"),
                     "mean_offset_whitened": res.provenance["mean_offset_whitened"],
                     "curve": [(c["episodes"], c["eval_success"]) for c in res.curve if c["eval_success"] is not None],
                     "wall_time_s": time.perf_counter() - t0})
        r = runs[-1]
        print(f"{algorithm:6s} {'all 160' if n_components is None else n_components:>7} directions: "
              f"{100 * r['final_success']:.0f} % after {r['episodes_used']} episodes, mean moved "
              f"{r['mean_offset_whitened']:.1f} whitened units")
    imitation = evaluate(policy, n_episodes=final_episodes, seed=123)
    out = {"env_id": ENV_ID, "task_env_kwargs": task, "demo_seed": 0, "refinement_seed": 1, "episodes": episodes,
           "final_eval": {"episodes": final_episodes, "seed": 123}, "imitation_success": imitation["success_rate"],
           "runs": runs, "quick": bool(args.quick)}
    with open(args.json + ".tmp", "w") as fh:
        json.dump(out, fh, indent=1, default=list)
    os.replace(args.json + ".tmp", args.json)
    print(f"imitation {100 * imitation['success_rate']:.0f} %")
    return out


if __name__ == "__main__":
    main()
