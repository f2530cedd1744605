#!/usr/bin/env python
"""How straight does (f)'s context map aim the strike's speed?  (issue 5, acceptance 3 diagnosis)

The angle-conditioned hockey primitive (f) of ``scripts/bench_hockey.py`` maps the target angle
``a`` to the mean weights by Eq. 2.23, with the context vector ``s = a`` (the thesis's
``"linear"``) or ``s = [a, a^2]`` (``"quadratic"``, the default; the decision is in
:mod:`promp_gym.experiments.hockey`'s docstring).  The teacher shoots every angle-set shot at
1.5 m with one blade speed and turns only the aim, so a conditioned mean that stays on the
teacher's family of strikes keeps that speed over the whole demonstrated range.  For each
demonstration seed this script fits both maps to the task's angle set and computes, by
kinematics only (:func:`promp_gym.experiments.hockey.impact_speeds`: ``|J(q) q_dot|`` of the
blade at the planned impact, no contact, no controller), the blade speed of the conditioned
means at ``--n-grid`` angles evenly over the demonstrated range, and its range (max - min).
About 3 s per seed.

Usage::

    OMP_NUM_THREADS=1 python scripts/diagnose_hockey_context_map.py --json OUT
        [--seeds 0 100000 200000 300000 400000] [--n-grid 7]

The measured numbers are in :mod:`promp_gym.experiments.hockey`'s docstring and the README.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from promp_gym.files import atomic_write_json  # noqa: E402
import promp_gym.experiments.hockey as hx  # noqa: E402
from promp_gym.core.promp import ContextualProMP  # noqa: E402
from promp_gym.demonstrations import collect_demonstration_sets  # noqa: E402
from promp_gym.policy import context_feature_vector  # noqa: E402
from promp_gym.tasks.hockey.env import HockeyEnv  # noqa: E402


def measure(seed: int, n_grid: int, model) -> dict:
    """Impact speeds of both maps' conditioned means on ``n_grid`` angles over seed ``seed``'s angle set."""
    ds = collect_demonstration_sets(hx.ENV_ID, names=["angle"], seed=int(seed))["angle"]
    angles = np.array([[ep["infos"]["rest_angle"]] for ep in ds.episodes])
    grid = np.linspace(angles.min(), angles.max(), int(n_grid))
    row = {"seed": int(seed), "angles": grid.tolist()}
    for kind in hx.CONTEXT_FEATURES:
        fitted = ContextualProMP.fit(ds.positions(), context_feature_vector(angles, kind), n_basis=hx.N_BASIS, dt=ds.dt)
        speeds = []
        for a in grid:
            promp = fitted.promp(context_feature_vector([a], kind))
            speeds.append(float(hx.impact_speeds(model, promp, promp.weight_mean)[0]))
        row[kind] = {"impact_speeds": speeds, "range": float(max(speeds) - min(speeds))}
    return row


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT", help="write the results to this JSON file")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 100000, 200000, 300000, 400000],
                    help="demonstration seeds (default 0 100000 200000 300000 400000)")
    ap.add_argument("--n-grid", type=int, default=7, help="angles over the demonstrated range (default 7)")
    args = ap.parse_args(argv)
    if args.n_grid < 2:
        ap.error(f"--n-grid must be an integer >= 2, got {args.n_grid}")
    if min(args.seeds) < 0:
        ap.error(f"--seeds must be non-negative, got {args.seeds}")
    t0 = time.perf_counter()
    env = HockeyEnv()
    rows = [measure(s, args.n_grid, env.model) for s in args.seeds]
    env.close()
    out = {"env_id": hx.ENV_ID, "n_basis": hx.N_BASIS, "t_impact": hx.IMPACT_TIME,
           "rows": rows, "seconds": time.perf_counter() - t0}
    atomic_write_json(args.json, out, indent=1)
    for r in rows:
        print(f"seed {r['seed']}: impact-speed range of the conditioned means "
              + ", ".join(f"{k} {r[k]['range']:.3f} m/s" for k in hx.CONTEXT_FEATURES))
    return out


if __name__ == "__main__":
    main()
