#!/usr/bin/env python
"""Robot hockey, Fig. 2.12 and Table 2.4 of the thesis (Sec. 2.5.5), on promp_gym/Hockey-v0.

Demonstrations: the task's two sets (``TASKS["promp_gym/Hockey-v0"]["demonstration_sets"]``,
recorded with :func:`promp_gym.demonstrations.collect_demonstration_sets`, seed ``--seed``):
10 straight shots at distances uniform in [1, 2] m ("distance") and 10 shots at angles uniform in
[-20, 20] degrees at 1.5 m ("angle").  Primitives over the seven joint positions, Gaussian bases:

(b) ``distance``  -- ``ProMP.fit`` of the distance set;
(c) ``angle``     -- ``ProMP.fit`` of the angle set;
(d) ``union``     -- ``ProMP.fit`` of both sets together;
(e) ``product``   -- ``ProMP.product([b, c])``, both activations 1 (Eq. 2.24);
(f) ``conditioned`` -- ``ContextualProMP.fit`` of the angle set with the demonstrations' resting
    angles as the context (Eq. 2.23), evaluated at target angles uniform in the demonstrated
    range (the goal's distance: the angle set's 1.5 m).

Each is executed ``--episodes`` times (``--conditioned-episodes`` for (f)) by the model-based
stochastic feedback controller (:class:`promp_gym.control.model_based.ModelBasedController`,
Sec. 2.4.4) on the env's acceleration interface, whose plant model is the joint-space double
integrator (``HockeyEnv.dynamics_model``); episode ``i`` is reset with seed ``10000 + i`` and the
controller's noise comes from ``numpy.random.default_rng(seed)``.

Costs (Table 2.4; the thesis does not give its cost functions, only what they penalise): the
distance-dataset cost penalises the angle's deviation from straight, ``(angle / 3 deg)^2``; the
angle-dataset cost penalises the distance's deviation from 1.5 m, ``((d - 1.5 m) / 0.1 m)^2``; the
combination cost is their sum.  Both are normalised by the env's success tolerances (3 degrees,
0.1 m), so a cost of 1 is a shot on the tolerance's edge.

Decision: ``--n-basis`` 15 per joint, not the thesis' 10, chosen on a pilot with the sets of
demonstration seed 1 (this script measures seed 0): the conditioned primitive (f) on 12 target
angles (seeded 1) shot at the 1.5-m goal with distance errors of +0.08 +- 0.05 m (12 bases, 75 %
success), -0.002 +- 0.048 m (15 bases, 100 %) and -0.09 +- 0.04 m (20 bases, 67 %); on seed 0
also 10 bases (+0.13 +- 0.12 m, 33 %), 25 (-0.13 m, 33 %) and 40 (-0.17 m, 17 %).  Why the
number of bases moves the distance: the demonstrations are measured joint trajectories, which
record the arm's yield when the blade meets the puck; a finer basis reproduces that yield in the
commanded motion (the reproduction then yields twice and shoots short), a coarser one smooths the
downswing (the impact differs the other way).  The angle is reproduced to within about 0.5 degrees
for any of these.

Executions of (b)-(e) are scored against the combination task's goal, straight at 1.5 m (so their
``success_rate`` says how often they solve both tasks at once); (f) against (target angle, 1.5 m).

Acceptance checks written to the JSON (issue 5): (1) reproduction cost within 10 % of the
demonstrations' on both sets; (2) the product's combination cost below the combination cost of
(b) and of (c); (3) >= 90 % success of (f) on random target angles.

Results (seed 0, 50 executions per primitive, 100 target angles; 73 s on the 2-core machine;
``OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json out/bench_hockey.json``), mean +- std:

=====================  ===============  ===============  ================  =====================
                       distance cost    angle cost       combination cost  resting angle / dist.
=====================  ===============  ===============  ================  =====================
demos, distance set    0.077 +- 0.083   --               --                0.00 +- 0.83 deg
demos, angle set       --               0.234 +- 0.202   --                1.503 +- 0.048 m
(b) distance           0.051 +- 0.052   6.50 +- 7.04     6.55 +- 7.05      0.30 +- 0.61 deg
(c) angle              18.1 +- 23.7     0.597 +- 1.357   18.7 +- 24.8      1.515 +- 0.076 m
(d) union              5.18 +- 7.84     3.39 +- 4.41     8.57 +- 9.76
(e) product (b)x(c)    0.021 +- 0.022   1.42 +- 1.65     1.44 +- 1.65      -0.34 +- 0.26 deg, 1.611 +- 0.044 m
(f) conditioned        --               0.306 +- 0.482   --                angle error 0.40 +- 0.44 deg
=====================  ===============  ===============  ================  =====================

Checks: (1) not met -- reproduction / demonstration cost 0.67 (distance set: the reproduced angles
spread 0.61 degrees against the demonstrations' 0.83) and 2.55 (angle set: the distances spread
0.076 m against 0.048 m); (2) met -- the product's combination cost 1.44 against 6.55 and 18.7,
its shots straight (-0.34 +- 0.26 degrees) at medium distance (1.61 m); (3) met -- 95 of 100
conditioned shots succeed (angle errors 0.40 +- 0.44 degrees, worst 1.34).  The angle primitive's
mean resting angle is -9.5 degrees against the demonstrations' -5.7 (the controller lets the
state drift along the directions in which the distribution is wide).

Usage::

    OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json bench_hockey.json [--figure fig.png]
        [--episodes 50] [--conditioned-episodes 100] [--seed 0] [--quick]

``--quick`` runs 3 executions per primitive (smoke test).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from promp_gym.experiments.hockey import (N_BASIS, REGULARIZATION, cost_ratio_interval, costs,  # noqa: E402
                                          plot_resting_positions, run_experiments)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT", help="write the results to this JSON file")
    ap.add_argument("--figure", metavar="PNG", help="also draw the Fig. 2.12-style resting positions")
    ap.add_argument("--episodes", type=int, default=50, help="executions per primitive (default 50)")
    ap.add_argument("--conditioned-episodes", type=int, default=100, help="target angles for (f) (default 100)")
    ap.add_argument("--n-basis", type=int, default=N_BASIS, help=f"Gaussian basis functions per joint (default {N_BASIS})")
    ap.add_argument("--regularization", type=float, nargs=2, default=REGULARIZATION, metavar=("POS", "VEL"),
                    help="the controller's state regularisation, position and velocity variances "
                         f"(default {REGULARIZATION[0]:g} {REGULARIZATION[1]:g})")
    ap.add_argument("--seed", type=int, default=0, help="demonstration and controller seed (default 0)")
    ap.add_argument("--quick", action="store_true", help="3 executions per primitive (smoke test)")
    args = ap.parse_args(argv)
    for name in ("episodes", "conditioned_episodes", "n_basis"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    if min(args.regularization) <= 0:
        ap.error(f"--regularization must be two positive variances, got {args.regularization}")
    n_ep = 3 if args.quick else args.episodes
    n_cond = 3 if args.quick else args.conditioned_episodes
    t_start = time.perf_counter()
    result = run_experiments(seed=args.seed, episodes=n_ep, conditioned_episodes=n_cond, n_basis=args.n_basis,
                             regularization=tuple(args.regularization))
    result["settings"]["quick"] = bool(args.quick)
    demo_rows, reps = result["demonstrations"], result["reproductions"]

    def ratio(rep, demo, key):
        return reps[rep][key]["mean"] / demo_rows[demo][key]["mean"]

    def shot_costs(row, key):
        pos = np.array(row["rest_positions"], dtype=float)
        return costs(pos[:, 0], pos[:, 1])[key]

    def interval(name, key):
        if len(reps[name]["rest_positions"]) < 2:
            return None
        return cost_ratio_interval(shot_costs(demo_rows[name], key), shot_costs(reps[name], key), seed=args.seed)

    r_dist = ratio("distance", "distance", "distance_cost")
    r_angle = ratio("angle", "angle", "angle_cost")
    comb = {k: reps[k]["combination_cost"]["mean"] for k in ("distance", "angle", "product")}
    result["checks"] = {
        "1_repro_over_demo_cost_distance_set": r_dist, "1_repro_over_demo_cost_angle_set": r_angle,
        "1_within_10_percent": bool(abs(r_dist - 1) <= 0.1 and abs(r_angle - 1) <= 0.1),
        "1_ratio_95_interval_distance_set": interval("distance", "distance_cost"),
        "1_ratio_95_interval_angle_set": interval("angle", "angle_cost"),
        "2_combination_costs": comb,
        "2_product_below_both": bool(comb["product"] < comb["distance"] and comb["product"] < comb["angle"]),
        "3_conditioned_success_rate": reps["conditioned"]["success_rate"],
        "3_at_least_90_percent": bool(reps["conditioned"]["success_rate"] >= 0.9),
    }
    result["seconds"] = time.perf_counter() - t_start
    with open(args.json, "w") as f:
        json.dump(result, f, indent=2)
    if args.figure:
        plot_resting_positions(result, args.figure)
    table = {k: {c: round(v[c]["mean"], 3) for c in ("distance_cost", "angle_cost", "combination_cost")}
             for k, v in {**{f"demo_{n}": r for n, r in demo_rows.items()}, **reps}.items()}
    print(json.dumps({"costs": table, "checks": result["checks"]}, indent=2))
    return result


if __name__ == "__main__":
    main()
