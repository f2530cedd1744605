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
    angles ``a`` as the context (Eq. 2.23; ``--context-features``: the context vector ``[a, a^2]``
    by default, the thesis's ``a`` with ``linear``; the decision and its pilot are in
    :mod:`promp_gym.experiments.hockey`'s docstring), evaluated at target angles uniform in the
    demonstrated range (the goal's distance: the angle set's 1.5 m).

Each is executed ``--episodes`` times (``--conditioned-episodes`` for (f)) by the model-based
stochastic feedback controller (:class:`promp_gym.control.model_based.ModelBasedController`,
Sec. 2.4.4) as the thesis ran it on the arm (Sec. 2.5.5): the controller gives the desired
accelerations, the desired positions are their second-order Euler integral, and the arm's
inverse-dynamics loop tracks them (:func:`promp_gym.experiments.hockey.execute` with
``feedback="reference"``; the module docstring of :mod:`promp_gym.experiments.hockey` has the
three decisions of this execution).  Episode ``i`` is reset with seed ``10000 + i``; the
controller's noise and the reference's start samples come from ``numpy.random.default_rng(seed)``.

Costs (Table 2.4; the thesis does not give its cost functions, only what they penalise): the
distance-dataset cost penalises the angle's deviation from straight, ``(angle / 3 deg)^2``; the
angle-dataset cost penalises the distance's deviation from 1.5 m, ``((d - 1.5 m) / 0.1 m)^2``; the
combination cost is their sum.  Both are normalised by the env's success tolerances (3 degrees,
0.1 m), so a cost of 1 is a shot on the tolerance's edge.  A shot whose simulation blew up or whose
blade missed the puck rests at angle 0, distance 0 and would score the best distance-set cost: it
is left out of the costs (and of the bootstrap intervals and the teacher pools below) and counted
in its row's ``unscored`` (``unstable`` + ``missed``; :func:`promp_gym.experiments.hockey.stats`),
which the printed table shows next to the costs.  Every row of the shipped JSON has 0.  (The
per-seed JSONs under ``scripts/results/hockey_seeds/`` predate these fields and score every
shot; none of their shots was unstable and the shortest rested 0.69 m out, far above the 1-cm
hit threshold, so none would have been unscored.)

Decision: ``--n-basis`` 15 per joint, not the thesis' 10, chosen on a pilot with the sets of
demonstration seed 1 (this script measures seed 0): the conditioned primitive (f) on 12 target
angles (seeded 1) shot at the 1.5-m goal with distance errors of +0.08 +- 0.05 m (12 bases, 75 %
success), -0.002 +- 0.048 m (15 bases, 100 %) and -0.09 +- 0.04 m (20 bases, 67 %); on seed 0
also 10 bases (+0.13 +- 0.12 m, 33 %), 25 (-0.13 m, 33 %) and 40 (-0.17 m, 17 %).  Why the
number of bases moves the distance: the demonstrations are measured joint trajectories, which
record the arm's yield when the blade meets the puck; a finer basis reproduces that yield in the
commanded motion (the reproduction then yields twice and shoots short), a coarser one smooths the
downswing (the impact differs the other way).  The angle is reproduced to within about 0.5 degrees
for any of these.  (This pilot ran the earlier execution, feedback on the measured arm state; it
and the re-pilot below conditioned (f) with the thesis's linear context, then the only one.)
Re-piloted with the current execution on demonstration seed 1, 30 target angles, 20 executions per
primitive (``OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json OUT --seed 1 --n-basis N
--episodes 20 --conditioned-episodes 30 --teacher-episodes 5 --no-diagnosis --context-features linear``;
the four JSONs are
in ``scripts/results/hockey_n_basis_pilot/``): (f) shot at distance errors of +0.13 +- 0.05 m
with 10 bases (27 % success), +0.07 +- 0.07 m with 12 (67 %), -0.000 +- 0.05 m with 15 (93 %)
and -0.08 +- 0.04 m with 20 (60 %), so 15 stays.

Executions of (b)-(e) are scored against the combination task's goal, straight at 1.5 m (so their
``success_rate`` says how often they solve both tasks at once); (f) against (target angle, 1.5 m).

Acceptance checks written to the JSON (issue 5; :func:`compute_checks`): (1) reproduction cost
within 10 % of the
demonstrations' on both sets, with a bootstrap 95 % interval of each ratio
(:func:`promp_gym.experiments.hockey.cost_ratio_interval`: the 10 demonstrations and the
executions both resampled; seeded with ``--seed``); (2) the product's combination cost below the
combination cost of (b) and of (c); (3) >= 90 % success of (f) on random target angles.

References for acceptance point 1, also in the JSON:

* ``teacher``: ``--teacher-episodes`` fresh shots of the demonstrator per set (other reset seeds,
  same sets): what a perfect reproduction -- the teacher itself -- scores against the ten
  demonstrations (``1_teacher_over_demo_cost``), and the probability that such a perfect
  reproduction lands within 10 % of the ten demonstrations' cost on each set and on both
  (``1_perfect_reproduction_pass_probability``: 20,000 draws of 10 "demonstrations" and
  ``--episodes`` "reproductions" from the teacher's pooled shots);
* ``diagnosis`` (skip with ``--no-diagnosis``): (i) each demonstration's own 15-basis fit and (ii)
  ``--diagnosis-episodes`` samples of the set's ProMP, (iii) as many midpoints of random pairs
  of demonstrations and (iv) samples of a Gaussian with the demonstrations' own mean and
  covariance (no prior), all played back open loop through the same stiff reference loop without
  the stochastic controller (:func:`promp_gym.experiments.hockey.playback`): (i) is what the basis
  and the playback lose, (ii) what the Gaussian over the weights shoots, (iii) whether
  interpolating strikes works, and the reproduction against (ii) is what the controller adds.

Independence of the pilots: the sets of seed ``s`` are reset with seeds ``s + 1000 k + i``, so seeds 0
and 1 share 9 of each set's 10 demonstrations; the pilots below on seed 1 were therefore not
independent of the measurement on seed 0.  Four recordings that share none (seeds 100000-400000,
``--no-diagnosis``; ``scripts/results/hockey_seeds/``) give distance-set ratios 0.88 / 0.83 / 0.97 /
1.22, angle-set ratios 1.11 / 4.34 / 3.07 / 2.67, the product below both single primitives on all,
and (f) 88 / 97 / 95 / 93 % success (README; seed 0: 93 %) with the default context ``[a, a^2]``.
The thesis's linear context (``--context-features linear``,
``scripts/results/hockey_seeds/linear_seed*.json``) gets 93 / 93 / 79 / 81 / 83 % (seeds 0,
100000-400000), while its conditioned means (``--conditioned-deterministic``) succeed in 96 / 100 /
95 / 96 / 99 %: the linear map's means already spread the distance 0.019-0.050 m (0.003-0.032 m
with ``[a, a^2]``), and the residual covariance adds the rest.

Execution decisions (:mod:`promp_gym.experiments.hockey`; each a parameter and an option here),
chosen on a pilot with the demonstration sets of seed 1, 100 executions per row ([20]: 20)
(distance-set ratio / angle-set ratio of reproduction to demonstration cost, i.e. the rows (b)
and (c) of ``OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json OUT --seed 1 --episodes 100
--feedback F --reference-start S --covariance-target C --tracking-gains KP KD``; the angle set's
demonstrations: 1.506 +- 0.052 m):

=============================================================  ===========  ======================
feedback, start; covariance target; tracking (kp, kd)           ratios       angle set: distance
=============================================================  ===========  ======================
measured state (earlier default); regularized; (400, 40) [20]   0.76 / 1.87  1.515 +- 0.069 m
reference, ProMP start; regularized; (400, 40) [20]             0.45 / 7.9   1.361 +- 0.044 m
reference, ProMP start; regularized; (10000, 200) [20]          0.47 / 0.17  1.501 +- 0.021 m
reference, ProMP start; closed_loop; (2500, 100)                0.88 / 2.27  1.452 +- 0.061 m
reference, ProMP start; closed_loop; (10000, 200) -- chosen     0.91 / 1.52  1.516 +- 0.062 m
reference, measured start; closed_loop; (10000, 200)            1.46 / 7.9   1.587 +- 0.117 m
as chosen, regularisation (1e-6, 1e-4)                          0.97 / 3.11  1.533 +- 0.085 m
=============================================================  ===========  ======================

The soft loop lets the arm yield a second time at the contact (the demonstrations already contain
one yield) and shoots short; the regularised gains lose 30-40 % of the spread even on the exact
model (the angle set's distances spread 0.021 m); from the measured start the controller acts on the
start's deviation from the ProMP's 10-sample start covariance.  ``closed_loop_iterations`` stays
at 3: the closed-loop standard deviations on the model (the ``model_analytic`` rows of
``scripts/diagnose_hockey_repro.py --seed 1 --covariance-target C --closed-loop-iterations I``;
distance / angle set, steps 300 and 500) are 0.88-1.00 / 0.79-0.89 after 3 iterations
and 0.95-1.02 / 0.82-0.95 after 30 (regularized: 0.63-0.92 / 0.56-0.72), but the gains grow with
the iterations (largest 11,000 -> 44,000 s^-2 at 3 / 30, regularized 3,600), and at regularisation
(1e-6, 1e-4) 30 iterations blow the spread up after the impact (2-38 times the ProMP's at step
700).  The full script on seed 1
(50 executions): ratios 0.78 / 1.01, product combination cost 0.41, (f) 94 % success (linear
context, ``--context-features linear``).

Results (demonstration seed 0, 50 executions per primitive, 100 target angles, 100 teacher shots
and 200 playbacks per diagnosis row per set; about 5 min on the 2-core machine, ``seconds`` in the JSON;
``OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json scripts/results/bench_hockey.json
--figure scripts/results/bench_hockey.png --conditioned-deterministic``), mean +- std:

=======================  ==============  ==============  ================  ===================================
                         distance cost   angle cost      combination cost  resting angle / distance
=======================  ==============  ==============  ================  ===================================
demos, distance set      0.077           --              --                0.00 +- 0.83 deg
demos, angle set         --              0.234           --                1.503 +- 0.048 m
teacher, distance set    0.108           --              --                -0.14 +- 0.98 deg
teacher, angle set       --              0.224           --                1.505 +- 0.047 m
(b) distance             0.065           7.68            7.74              -0.03 +- 0.77 deg
(c) angle                15.2            0.718           15.9              -6.65 +- 9.61 deg, 1.508 +- 0.084 m
(d) union                6.81            5.14            11.9
(e) product (b)x(c)      0.026           0.387           **0.414**         -0.49 +- 0.02 deg, 1.562 +- 0.005 m
(f) conditioned          --              0.267           --                93 / 100 succeed, 1.524 +- 0.046 m
=======================  ==============  ==============  ================  ===================================

Checks: (1) **not met** -- reproduction / demonstration cost 0.85 on the distance set (95 %
interval 0.41-2.45) and 3.07 on the angle set (1.03-7.89); (2) met -- the product's combination
cost 0.41 against 7.74 and 15.9 (thesis 2.52 against 6.21 and 25.97), its shots straight
(-0.49 +- 0.02 degrees) at medium distance (1.56 m); (3) met -- 93 of 100 conditioned shots succeed.

Why (1) is missed, from the reference rows (seed 0):

* Sampling.  The teacher's own fresh shots score 1.40 and 0.96 times the ten demonstrations'
  cost, and a perfect reproduction would land within 10 % with probability 0.17 (distance set),
  0.16 (angle set) and 0.03 on both: with ten demonstrations a point estimate within 10 % is
  mostly luck.  (The thesis' own demonstration costs carry standard deviations as large as their
  means, 1.20 +- 1.18 and 2.21 +- 2.95.)
* The representation, on the angle set (playback rows, 200 each): each demonstration's own fit
  played back scores 1.13 (the basis and the playback keep the shots), and midpoints of random
  pairs of demonstrations score 0.62 (distances 1.505 +- 0.038 m: interpolating two strikes
  works), but samples of the angle ProMP score 3.53 (1.527 +- 0.087 m), and samples of a Gaussian
  with the demonstrations' own mean and covariance alone 4.67.  The reproduction (3.07,
  1.508 +- 0.084 m) follows its ProMP.
* Why the Gaussian's samples miss (``1_impact_speed_std``, kinematics of the same 200 samples,
  :func:`promp_gym.experiments.hockey.impact_speed_diagnosis`): the distance follows the blade's
  speed at the planned impact (correlation 0.95 over the fits, 0.97 over the samples), and that
  speed is a nonlinear function of the weights.  Its first-order part at the ProMP mean spreads
  0.043 m/s over the fits and 0.038 over the samples (the Gaussian reproduces it), the
  second-order remainder 0.026 and 0.045.  On the demonstrations the two cancel in part
  (correlation -0.47: the teacher turns the swing without changing its speed), so their speed
  spreads 0.038 m/s; the samples combine several swings' deviations and leave that curved family,
  the remainder no longer cancels (correlation +0.02) and the speed spreads 0.060 m/s, which is
  the distance spread of 0.087 against 0.048 m.  Plain geometry predicts the size: velocity
  vectors of one length ``v`` turned by Gaussian angles of spread ``s`` have a chord deficit of
  mean ``v s^2 / 2`` and std ``v s^2 / sqrt(2)``, 0.028 and 0.040 m/s for ``v`` = 1.80 m/s and the
  resting angles' ``s`` = 10.2 degrees, against the remainder's measured 0.033 and 0.045 over the
  samples.  On the distance set (straight swings at several
  speeds, a nearly linear family) the remainder is 0.0005 m/s against a 0.25 m/s spread, which is
  why that set's samples keep their shots (1.24).  A Gaussian over joint-space weights cannot
  represent this curved family; the conditioned primitive (f) sidesteps it by removing the angle
  from the spread and, with the context ``[a, a^2]``, by following the curve with its mean (93 %
  success).
* The miss grows with the demonstrated spread of angles, as the chord deficit says it should
  (``OMP_NUM_THREADS=1 python scripts/diagnose_hockey_angle_spread.py --json OUT``, 88-152 s: the
  task's angle-set seeds with targets in [-h, h] degrees, 200 ProMP samples played back per row,
  no controller; ``scripts/results/diag_angle_spread.json``).  ProMP samples over demonstrations'
  cost: 0.94 at h = 5 (angle std 3.2 degrees),
  1.07 at h = 10 (5.5 degrees), 3.21 at h = 20 (10.2 degrees, the benchmark's set); the samples'
  distance spread 0.044, 0.045 and 0.084 m against the demonstrations' 0.048 m each time, the
  impact-speed remainder 0.004, 0.014 and 0.043 m/s.  So with ten shots over +-10 degrees the
  representation itself would keep the demonstrations' cost; the task keeps its +-20 degree set
  (chosen before this was measured, and the range over which (f) and the refinement are judged),
  and acceptance point 1 stays missed on it.
* The controller, on the distance set: 0.85 against its ProMP samples' 1.24 (angles 0.77 against
  0.93 degrees): it still reproduces only part of the spread; midpoints 0.52, the empirical
  Gaussian 1.14, the demonstrations' own fits 1.08.
* 50 draws are not enough for these rows: with 50 ProMP samples the angle set's ratio came out
  2.8 and 6.1 for two streams.

Earlier execution (feedback on the measured arm state, regularized gains, the env's (400, 40)):
ratios 0.67 and 2.55 on seed 0, product 1.44, (f) 95 % (linear context); run it with ``--feedback measured
--covariance-target regularized --tracking-gains 400 40 --context-features linear``.  Its diagnosis, measured by
``OMP_NUM_THREADS=1 python scripts/diagnose_hockey_repro.py --json OUT --seed 1`` (pilot
seed 1, 20 executions a row unless stated; one-off controller variants whose code was not kept):

* The controller under-reproduced the distribution: the executed joint angles' standard
  deviation before the impact (step 500) was 0.59-0.92 of the ProMP's, on the env as on its own
  plant model.  Cause: the gains invert Sigma_t + R and map it to Sigma_{t+1} while the loop
  carries Sigma_t (now ``covariance_target="closed_loop"``).  Along the ProMP's smallest
  covariance directions (10 demonstrations give rank 9 in the 14-dimensional state) the executed
  variance was 20-170 times the ProMP's.
* The start: the env starts the arm with independent uniform +-5 mrad joint noise, the ProMP's
  start covariance is a 10-sample estimate of it with spurious start-strike correlations, and
  the controller conditioned the strike on them: without its injected noise it still spread the
  angle set's shots over 5.0 deg (now the reference starts in the ProMP's start distribution).
* The injected noise (10 rad/s^2 median, 30 max at 1 ms) saturated the wrist motors on about 100
  steps per execution; removing the torque limits changed the shots by less than the sampling
  noise.  The double integrator was not what was wrong (measured acceleration within 0.02-0.09
  rad/s^2 RMS of the action with unlimited torques).
* Regularisation sweep (distance-set ratio, angle-set ratio): (1e-5, 1e-3) 0.68, 1.67;
  (1e-6, 1e-4) 2.11, 5.8; (3e-7, 3e-5) 3.6, 5.4; from (1e-7, 1e-5) down the closed loop diverged.

Usage::

    OMP_NUM_THREADS=1 python scripts/bench_hockey.py --json bench_hockey.json [--figure fig.png]
        [--episodes 50] [--conditioned-episodes 100] [--seed 0] [--regularization 1e-5 1e-3]
        [--feedback reference] [--reference-start promp] [--covariance-target closed_loop] [--tracking-gains 10000 200]
        [--teacher-episodes 100] [--diagnosis-episodes 200] [--no-diagnosis] [--quick]
        [--context-features quadratic] [--conditioned-deterministic]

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

from promp_gym.files import atomic_write_json  # noqa: E402
from promp_gym.control.model_based import COVARIANCE_TARGETS  # noqa: E402
from promp_gym.experiments.hockey import (CONTEXT_FEATURES, FEEDBACK, N_BASIS, REGULARIZATION,  # noqa: E402
                                          TRACKING_GAINS, cost_ratio_interval, costs, plot_resting_positions,
                                          run_experiments, scored_mask)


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


#: the cost each demonstration set is judged by (Table 2.4): the distance set's shots should go
#: straight, the angle set's 1.5 m.
SET_COSTS = {"distance": "distance_cost", "angle": "angle_cost"}


def shot_costs(row, key) -> np.ndarray:
    """Per-shot ``key`` cost (:func:`promp_gym.experiments.hockey.costs`) of a row's scored resting
    positions (an unstable or missed shot rests at (0, 0) and is left out, ``scored_mask``)."""
    pos = np.array(row["rest_positions"], dtype=float).reshape(-1, 2)[scored_mask(row)]
    return costs(pos[:, 0], pos[:, 1])[key]


def cost_ratio(result, rep: str, demo: str, key: str) -> float:
    """Acceptance point 1's ratio: reproduction ``rep``'s mean ``key`` cost over demonstration set
    ``demo``'s (each set by its own cost, :data:`SET_COSTS`)."""
    return result["reproductions"][rep][key]["mean"] / result["demonstrations"][demo][key]["mean"]


def compute_checks(result, seed: int, n_reproductions: int) -> dict:
    """The acceptance checks of the module docstring from a :func:`run_experiments` result.

    (1) reproduction over demonstration cost on each set by its own cost (:func:`cost_ratio`), with
    bootstrap intervals seeded with ``seed``; (2) the product's combination cost below (b)'s and
    (c)'s; (3) (f)'s success rate; and, when the result has them, the teacher's and the playback
    diagnosis's ratios (``n_reproductions`` shots per perfect-reproduction draw) and the impact
    speed's spreads.
    """
    demo_rows, reps = result["demonstrations"], result["reproductions"]

    def interval(name, key):
        if min(demo_rows[name]["scored"], reps[name]["scored"]) < 2:
            return None
        return cost_ratio_interval(shot_costs(demo_rows[name], key), shot_costs(reps[name], key), seed=seed)

    r_dist = cost_ratio(result, "distance", "distance", SET_COSTS["distance"])
    r_angle = cost_ratio(result, "angle", "angle", SET_COSTS["angle"])
    comb = {k: reps[k]["combination_cost"]["mean"] for k in ("distance", "angle", "product")}
    checks = {
        "1_repro_over_demo_cost_distance_set": r_dist, "1_repro_over_demo_cost_angle_set": r_angle,
        "1_within_10_percent": bool(abs(r_dist - 1) <= 0.1 and abs(r_angle - 1) <= 0.1),
        "1_ratio_95_interval_distance_set": interval("distance", SET_COSTS["distance"]),
        "1_ratio_95_interval_angle_set": interval("angle", SET_COSTS["angle"]),
        "2_combination_costs": comb,
        "2_product_below_both": bool(comb["product"] < comb["distance"] and comb["product"] < comb["angle"]),
        "3_conditioned_success_rate": reps["conditioned"]["success_rate"],
        "3_at_least_90_percent": bool(reps["conditioned"]["success_rate"] >= 0.9),
    }
    if "conditioned_deterministic" in reps:
        checks["3_conditioned_deterministic_success_rate"] = reps["conditioned_deterministic"]["success_rate"]
    teacher = result.get("teacher")
    if teacher:
        checks["1_teacher_over_demo_cost"] = {
            n: teacher[n][k]["mean"] / demo_rows[n][k]["mean"] for n, k in SET_COSTS.items()}
        pools = {n: np.concatenate([shot_costs(demo_rows[n], k), shot_costs(teacher[n], k)])
                 for n, k in SET_COSTS.items()}
        checks["1_perfect_reproduction_pass_probability"] = perfect_reproduction_pass_probability(
            pools, n_demos={n: demo_rows[n]["scored"] for n in SET_COSTS}, n_reproductions=n_reproductions, seed=seed)
    diag = result.get("diagnosis")
    if diag:
        checks["1_diagnosis_over_demo_cost"] = {
            n: {row: diag[n][row][k]["mean"] / demo_rows[n][k]["mean"]
                for row in ("demo_fits", "demo_midpoints", "empirical_samples", "promp_samples")}
            for n, k in SET_COSTS.items()}
        # the blade's speed at the planned impact (kinematics; impact_speed_diagnosis): the spread
        # of the speed, of its first-order part and of the remainder, and how the two go together
        checks["1_impact_speed_std"] = {
            n: {row: {"speed": diag[n]["impact_speed"][row]["speed"]["std"],
                      "linear": diag[n]["impact_speed"][row]["linear"]["std"],
                      "remainder": diag[n]["impact_speed"][row]["remainder"]["std"],
                      "corr_linear_remainder": diag[n]["impact_speed"][row]["corr_linear_remainder"],
                      "corr_speed_distance": diag[n]["impact_speed"][row].get("corr_speed_distance")}
                for row in ("demo_fits", "promp_samples")}
            for n in SET_COSTS}
    return checks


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
    ap.add_argument("--reference-start", choices=("promp", "measured"), default="promp",
                    help="where the tracked reference starts: a ProMP start sample (default) or the arm's reset state")
    ap.add_argument("--covariance-target", choices=COVARIANCE_TARGETS, default="closed_loop",
                    help="what the controller's gains match (default closed_loop)")
    ap.add_argument("--tracking-gains", type=float, nargs=2, default=TRACKING_GAINS, metavar=("KP", "KD"),
                    help=f"the reproducing env's PD (default {TRACKING_GAINS[0]:g} {TRACKING_GAINS[1]:g})")
    ap.add_argument("--teacher-episodes", type=int, default=100,
                    help="fresh demonstrator shots per set, the perfect-reproduction reference (default 100)")
    ap.add_argument("--diagnosis-episodes", type=int, default=200,
                    help="ProMP samples, demonstration midpoints and empirical-Gaussian samples played back per set "
                         "(default 200)")
    ap.add_argument("--no-diagnosis", action="store_true",
                    help="skip playing back the demonstrations' own fits and the ProMPs' samples")
    ap.add_argument("--conditioned-deterministic", action="store_true",
                    help="also shoot (f)'s targets with the conditioned means (no controller noise, the reference "
                         "started at the start distribution's mean): a diagnosis row")
    ap.add_argument("--context-features", choices=CONTEXT_FEATURES, default=CONTEXT_FEATURES[0],
                    help="(f)'s context vector from the target angle a: [a, a^2] (default quadratic) or the thesis's a "
                         "(linear)")
    ap.add_argument("--seed", type=int, default=0, help="demonstration and controller seed (default 0)")
    ap.add_argument("--quick", action="store_true", help="3 executions per primitive (smoke test)")
    args = ap.parse_args(argv)
    for name in ("episodes", "conditioned_episodes", "n_basis", "diagnosis_episodes"):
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
                             reference_start=args.reference_start,
                             teacher_episodes=n_teacher, diagnose=not args.no_diagnosis,
                             diagnosis_episodes=3 if args.quick else args.diagnosis_episodes,
                             conditioned_deterministic=args.conditioned_deterministic,
                             context_features=args.context_features)
    result["settings"]["quick"] = bool(args.quick)
    result["checks"] = compute_checks(result, seed=args.seed, n_reproductions=n_ep)
    result["seconds"] = time.perf_counter() - t_start
    atomic_write_json(args.json, result, indent=2)
    if args.figure:
        plot_resting_positions(result, args.figure)
    demo_rows, reps = result["demonstrations"], result["reproductions"]
    table = {k: {**{c: round(v[c]["mean"], 3) for c in ("distance_cost", "angle_cost", "combination_cost")},
                 "unscored": v["unscored"]}
             for k, v in {**{f"demo_{n}": r for n, r in demo_rows.items()},
                          **{f"teacher_{n}": r for n, r in result["teacher"].items()}, **reps}.items()}
    print(json.dumps({"costs": table, "checks": result["checks"]}, indent=2))
    return result


if __name__ == "__main__":
    main()
