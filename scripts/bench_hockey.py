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
demonstrations' on both sets, with a bootstrap 95 % interval of each ratio
(:func:`promp_gym.experiments.hockey.cost_ratio_interval`: the 10 demonstrations and the
executions both resampled; seeded with ``--seed``); (2) the product's combination cost below the
combination cost of (b) and of (c); (3) >= 90 % success of (f) on random target angles.

Decision: the controller's state regularisation ``--regularization`` stays at the controller's
default (1e-5 rad^2, 1e-3 rad^2/s^2), the setting of the sweep below (pilot, demonstration seed 1)
that came closest to the demonstrations' costs; a parameter of :func:`run_experiments`.

Results (seed 0, 50 executions per primitive, 100 target angles; 94 s on the 2-core machine shared
with two other jobs; ``OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json out/bench_hockey.json``),
mean +- std:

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

Checks: (1) not met -- reproduction / demonstration cost 0.67 (95 % interval 0.36-1.88; the
reproduced angles spread 0.61 degrees against the demonstrations' 0.83) on the distance set and
2.55 (interval 1.01-5.98; the distances spread 0.076 m against 0.048 m) on the angle set;
(2) met -- the product's combination cost 1.44 against 6.55 and 18.7, its shots straight
(-0.34 +- 0.26 degrees) at medium distance (1.61 m); (3) met -- 95 of 100 conditioned shots succeed
(angle errors 0.40 +- 0.44 degrees, worst 1.34).  The angle primitive's mean resting angle is
-9.5 degrees against the demonstrations' -5.7.

Why (1) is missed (pilot seed 1, 20 executions a row unless stated).  The tracked ProMP samples,
the controller with and without its injected noise and from the ProMP's start, and the plant-model
spreads of the default controller are measured by
``OMP_NUM_THREADS=1 python scripts/diagnose_hockey_repro.py --json out/diag.json --seed 1``; the
controller variants (target, iterated), the unlimited torques and the commanded-trajectory fit
were one-off experiments whose code was not kept (none improved the costs):

* Sampling.  The demonstrations' own cost moves with their seed: over demonstration seeds 0-5 the
  distance set's cost is 0.077, 0.077, 0.116, 0.100, 0.098, 0.113 and the angle set's 0.234,
  0.269, 0.278, 0.206, 0.206, 0.298 (+-20 %); a mean of 50 squared shots moves by about
  sqrt(2/50) = 20 % more.  The distance-set miss is inside the bootstrap interval, the angle-set
  miss only just outside it.  With the demonstrations of seed 0 fixed, the controller's noise
  seeds 0, 1, 2 (50 executions each) give ratios 0.67, 0.70, 0.76 and 2.55, 2.32, 2.57: for given
  demonstrations the misses are systematic, not execution noise.
* (a) The fitted ProMP itself, its samples executed through a tracking path (acceleration plus
  the demonstrator's PD) without the stochastic controller: cost ratio 1.21 on the distance set
  (angles 0.03 +- 0.92 deg) and 3.5 on the angle set -- its distances spread like the
  demonstrations' (0.064 m) but its mean shoots 8 cm short (1.427 m).  The outcome distance
  hangs on the represented impact: the demonstrations are measured joint trajectories, which
  record the arm's yield at contact; the 15-basis fit smooths it, the reconstructed commanded
  trajectories (integrated from the demonstrator's accelerations) fitted instead shoot 10 cm
  long (1.60 m, ratio 5.9).  The distance scale of the cost is 0.1 m, so such biases alone cost as
  much as the demonstrations' whole spread.
* (b) The controller under-reproduces the distribution: the executed joint angles' standard
  deviation before the impact (step 500) is 0.59-0.92 of the ProMP's (distance set) and
  0.71-0.86 (angle set), on the env as on its own plant model (0.60-0.92, 300 rollouts).  Cause:
  the gains invert Sigma_t + R (the regularisation) and map it to Sigma_{t+1}, while the
  closed loop carries the true Sigma_t, so each step loses about F R F^T and the loss accumulates
  (F is near the identity over 1 ms).  Along the ProMP's smallest covariance directions (those only
  the weight prior spans: 10 demonstrations give rank 9 in the 14-dimensional state) the executed
  variance is instead 20-170 times the ProMP's.  On the distance set this under-reproduction is the
  miss (angles 0.63 deg against 0.83).  Making the loop match exactly (target Sigma_{t+1} + R, or
  three iterations of F (Sigma_t + R) F^T = Sigma_{t+1} - noise + F R F^T) brought the plant
  model to about 0.85-1.15 but made the env's shots worse (iterated: ratios 2.0 and 9.0 at
  R = (1e-5, 1e-3), 4.6 and 20 at (1e-6, 1e-4); target variant at (1e-6, 1e-4): 2.1 and 10.6),
  see the next point; neither was kept.
* The start.  The env starts the arm with independent uniform +-5 mrad joint noise; the ProMP's
  start covariance is a 10-sample estimate of it, and its correlation with the strike is
  spurious (the demonstrator's PD forgets the start).  The controller conditions the strike on the
  start through these correlations: without its injected noise (``deterministic=True``) it still
  spreads the angle set's shots over 5.0 deg; on the plant model a matching controller reproduces
  the ProMP's spread from the ProMP's own start (0.85-1.0) but 1.2-2.4 times it from the env's
  start (iterated variant, R = (1e-6, 1e-4)).  From the ProMP's start distribution that
  controller shot the distance set at ratio 0.92 (angles 0.04 +- 0.80 deg) and the angle set
  at -6.8 +- 10.1 deg (demonstrations -6.5 +- 9.0) but with distances spread 0.087 m (ratio 2.9).
* (c) Torque saturation: the injected noise (10 rad/s^2 median, 30 max at 1 ms) saturates the wrist
  motors on about 100 steps per execution (10-20 without it).  Removing the torque limits
  changed the shots by less than the sampling noise (target variant at (1e-6, 1e-4): cost ratios
  1.85 against 1.84 and 6.8 against 7.5, 15 executions); the injected noise itself doubles the
  angle set's distance spread (0.030 m without, 0.069 m with).
* (d) The plant model: with unlimited torques the measured acceleration follows the action to
  0.02-0.09 rad/s^2 RMS before the impact (1-3 with the limits, from the clipped steps; same
  variant); the double integrator is not what is wrong.

Regularisation sweep (pilot seed 1, 20-30 executions; distance-set ratio, angle-set ratio):
(1e-5, 1e-3) 0.68, 1.67; (1e-6, 1e-4) 2.11, 5.8; (3e-7, 3e-5) 3.6, 5.4; from (1e-7, 1e-5) down
the closed loop diverges on the plant model (angle set).  No setting meets both; the default is kept.

Usage::

    OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json bench_hockey.json [--figure fig.png]
        [--episodes 50] [--conditioned-episodes 100] [--seed 0] [--regularization 1e-5 1e-3] [--quick]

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

from promp_gym.control.model_based import COVARIANCE_TARGETS  # noqa: E402
from promp_gym.experiments.hockey import (FEEDBACK, N_BASIS, REGULARIZATION, TRACKING_GAINS,  # noqa: E402
                                          cost_ratio_interval, costs, plot_resting_positions, run_experiments)


def perfect_reproduction_pass_probability(pools: dict, n_demos: dict, n_reproductions: int, n_draws: int = 20000,
                                          tolerance: float = 0.1, seed: int = 0) -> dict:
    """How often a reproduction that *is* the teacher meets acceptance point 1.

    ``pools[name]`` are per-shot costs of the teacher on set ``name`` (its demonstrations and its
    fresh shots: one distribution).  Each draw takes ``n_demos[name]`` shots as the
    demonstrations and ``n_reproductions`` others as the reproduction (both with replacement
    from the pool) and checks ``|mean(rep) / mean(demo) - 1| <= tolerance``; returns the
    fraction of draws per set and for both sets at once (independent sets).
    """
    rng = np.random.default_rng(seed)
    out = {}
    for name, pool in pools.items():
        pool = np.asarray(pool, dtype=float)
        d = pool[rng.integers(0, pool.size, (n_draws, int(n_demos[name])))].mean(axis=1)
        r = pool[rng.integers(0, pool.size, (n_draws, int(n_reproductions)))].mean(axis=1)
        out[name] = float(np.mean(np.abs(r / d - 1) <= tolerance))
    out["both"] = float(np.prod([out[n] for n in pools]))
    return out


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
    ap.add_argument("--feedback", choices=FEEDBACK, default="reference",
                    help="the controller's loop: on the tracked reference (default) or the measured arm state")
    ap.add_argument("--covariance-target", choices=COVARIANCE_TARGETS, default="closed_loop",
                    help="what the controller's gains match (default closed_loop)")
    ap.add_argument("--tracking-gains", type=float, nargs=2, default=TRACKING_GAINS, metavar=("KP", "KD"),
                    help=f"the reproducing env's PD (default {TRACKING_GAINS[0]:g} {TRACKING_GAINS[1]:g})")
    ap.add_argument("--teacher-episodes", type=int, default=100,
                    help="fresh demonstrator shots per set, the perfect-reproduction reference (default 100)")
    ap.add_argument("--no-diagnosis", action="store_true",
                    help="skip playing back the demonstrations' own fits and the ProMPs' samples")
    ap.add_argument("--seed", type=int, default=0, help="demonstration and controller seed (default 0)")
    ap.add_argument("--quick", action="store_true", help="3 executions per primitive (smoke test)")
    args = ap.parse_args(argv)
    for name in ("episodes", "conditioned_episodes", "n_basis"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    if args.teacher_episodes < 0:
        ap.error(f"--teacher-episodes must be >= 0, got {args.teacher_episodes}")
    if min(args.tracking_gains) < 0:
        ap.error(f"--tracking-gains must be >= 0, got {args.tracking_gains}")
    if min(args.regularization) <= 0:
        ap.error(f"--regularization must be two positive variances, got {args.regularization}")
    n_ep = 3 if args.quick else args.episodes
    n_cond = 3 if args.quick else args.conditioned_episodes
    t_start = time.perf_counter()
    n_teacher = min(args.teacher_episodes, 3) if args.quick else args.teacher_episodes
    result = run_experiments(seed=args.seed, episodes=n_ep, conditioned_episodes=n_cond, n_basis=args.n_basis,
                             regularization=tuple(args.regularization), feedback=args.feedback,
                             covariance_target=args.covariance_target, tracking_gains=tuple(args.tracking_gains),
                             teacher_episodes=n_teacher, diagnose=not args.no_diagnosis)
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
    teacher = result["teacher"]
    if teacher:
        keys = {"distance": "distance_cost", "angle": "angle_cost"}
        result["checks"]["1_teacher_over_demo_cost"] = {
            n: teacher[n][k]["mean"] / demo_rows[n][k]["mean"] for n, k in keys.items()}
        pools = {n: np.concatenate([shot_costs(demo_rows[n], k), shot_costs(teacher[n], k)]) for n, k in keys.items()}
        result["checks"]["1_perfect_reproduction_pass_probability"] = perfect_reproduction_pass_probability(
            pools, n_demos={n: len(demo_rows[n]["rest_positions"]) for n in keys}, n_reproductions=n_ep, seed=args.seed)
    diag = result["diagnosis"]
    if diag:
        keys = {"distance": "distance_cost", "angle": "angle_cost"}
        result["checks"]["1_diagnosis_over_demo_cost"] = {
            n: {row: diag[n][row][k]["mean"] / demo_rows[n][k]["mean"] for row in ("demo_fits", "promp_samples")}
            for n, k in keys.items()}
    result["seconds"] = time.perf_counter() - t_start
    with open(args.json, "w") as f:
        json.dump(result, f, indent=2)
    if args.figure:
        plot_resting_positions(result, args.figure)
    table = {k: {c: round(v[c]["mean"], 3) for c in ("distance_cost", "angle_cost", "combination_cost")}
             for k, v in {**{f"demo_{n}": r for n, r in demo_rows.items()},
                          **{f"teacher_{n}": r for n, r in result["teacher"].items()}, **reps}.items()}
    print(json.dumps({"costs": table, "checks": result["checks"]}, indent=2))
    return result


if __name__ == "__main__":
    main()
