#!/usr/bin/env python
"""Table 2.2 of the thesis on ``promp_gym/ViaPoint-v0``: average cost of each controller.

Usage::

    python scripts/bench_via_point.py --json scripts/results/bench_via_point.json \
        [--trials 10] [--reproductions 1000] [--demos 200] [--tuning-rollouts 500] [--seed 0] [--quick]

Per trial ``i`` (``--trials``, default 10):

1. ``--demos`` (200) demonstrations of the optimal controller are regenerated with
   demonstration seed ``seed + 10000 (i + 1)`` on the reproduction task (via-points
   ``DEFAULT_VIA_POINTS``), and as many with seed ``seed + 10000 (i + 1) + 5000`` on the
   second task of the combination experiment (``COMBINATION_VIA_POINTS``).
2. Every controller is built from them; the baselines' free parameters are searched on
   the true cost (Eq. 2.4) with ``--tuning-rollouts`` rollouts whose plant noise and
   controller noise are both seeded separately from the evaluation's (tuning seed
   ``seed + 1000000 + i`` and tuning controller seed ``seed + 4000000 + i``, common to all
   candidates; evaluation seed ``seed + 2000000 + i`` and controller seed
   ``seed + 3000000 + i``, common to all controllers).  Of the tuned controllers only
   ``model_free_gaussian`` draws controller noise, so its search no longer sees the
   evaluation's noise stream (it did until the audit; the DMP and inverse-covariance
   searches are noise-free in the controller and unaffected).
3. Each controller runs ``--reproductions`` (1000) episodes with the vectorised
   simulator :func:`promp_gym.tasks.via_point.batch.rollout_batch`.

The offsets are ``SEED_OFFSETS``; :func:`seed_ranges` gives each kind's seeds and
``--trials`` / ``--demos`` values whose ranges would overlap (more than 99 trials at
200 demonstrations: the demonstration seeds would reach the tuning seeds) are refused.

Rows.  ``reproduction``: ``optimal`` (the LQR demonstrator; its exact expected cost from
the Riccati recursion is reported next to it and must agree within 3 standard errors),
``promp_ridge`` / ``promp_jerk`` (ProMP fitted with ridge / jerk regularisation, run by
the model-based stochastic feedback controller of Sec. 2.4.4), ``model_free_gaussian``,
``dmp`` and ``inv_cov`` (:mod:`promp_gym.control.baselines`).  ``combination``: the two
primitives co-activated with equal weights by ``ProMP.product`` (Eq. 2.24) and run on
the task whose cost adds both tasks' via-point terms (all four via-points) to one action
term ``sum u^T R u`` (a decision: the thesis "adds the cost functions of the two tasks";
read literally, with the action term twice, its combination optimum is at least the sum of
the two tasks' optima, 2.07e4 + C2*, so Table 2.2's 3.36e4 would need C2* <= 1.29e4, which
the thesis does not report; this package's second task alone costs 2.50e4 against 3.21e4 for
the first, so one action term it is); ``optimal`` is the LQR of that cost; ``dmp`` averages the two DMPs in weight
space (Fig. 2.5(b): the combination interpolates the two mean trajectories);
``inv_cov`` tracks the product distribution with the inverse-covariance gains (the
thesis does not say how it combined that controller; the product is the
distribution the ProMP row uses, so both rows see the same information).
Extra rows under ``extra`` (not part of Table 2.2): the inverse-covariance controller
without acceleration feed-forward, closer to a plain impedance tracker.  (The Table row has the
feed-forward, a decision: the thesis does not say whether its controller had one; without it the
controller lags behind the via-points, as its Fig. 2.2(c) describes.)  Not built: the thesis's
rows "Opt. Ctl. - Gaus. Dist.", "GMM/GMR - Min Int." and "DMP with Low Gains" (``THESIS`` lists
the rows that are).

ProMP settings (chosen once, before the benchmark seeds were run, and the same for
every trial): ``n_basis = 40``, ``width_factor = 1.5`` for both ProMP rows and the
combination, ridge ``lambda = 1e-12`` (the thesis' default) and ``jerk_weight = 1e-13``
(position^2 per jerk^2) for the jerk row; model-based controller with
``regularization = (1e-5, 1e-3)``, ``discretization = "exact"``.  Why: a pilot on
demonstration seeds 0, 1000 and 2000 (not used here; 200 demonstrations, 2000
reproductions each) gave mean cost / optimal = 1.125 for 30 bases of width factor 2.0
(the first shipped setting; ViaPoint-v0 now ships 40 / 1.5), 1.057 (30, 1.5), 1.059 (40, 1.5) and 1.076 (50, 1.5) with the
ridge fit and, at 40 / 1.5, 1.057 / 1.048 / 1.055 / 1.080 / 1.144 with jerk weights
1e-14 / 1e-13 / 1e-12 / 1e-11 / 1e-10.  The jerk penalty pays off only with a rich basis
(>= 40) and a small weight, as the issue notes; one basis for both rows makes the
regulariser the only difference between them.  The combination uses the ridge fit (plain Alg. 1).

Baseline searches (log-spaced grids, then two rounds of local refinement around the
best point with halved steps): DMP stiffness ``K`` in [10, 1e4] 1/s^2 and damping ratio
in [0.35, 1.4]; inverse-covariance scale in [1e-3, 100] m^2/s^2 and damping ratio in
[0.35, 1.4]; model-free Gaussian regularisation in [1e-12, 1].  The chosen values of
every trial are in the JSON.

Each entry: ``mean`` and ``std`` over all reproductions of all trials, ``trial_means``,
``std_over_trials`` (spread of the per-trial means), ``standard_error``,
``ratio_to_optimal`` (mean / exact expected optimal cost of the same task),
``success_rate`` and, for tuned rows, ``tuned`` (chosen parameters per trial).

``--quick`` (2 trials, 200 reproductions, 200 tuning rollouts) is the smoke test used by
``tests/scripts/test_bench_via_point.py``.
"""
from __future__ import annotations

import argparse
import itertools
import os
import platform
import sys
import time
import warnings

import numpy as np

from promp_gym.files import atomic_write_json
import promp_gym
from promp_gym.control import ModelBasedController
from promp_gym.control.baselines import DMPController, InverseCovarianceController, ModelFreeGaussianController

# the inverse-covariance search tries damping ratios (0.35, 0.5, 1.4) at which the capped stiffness (at the
# fixed start, where the variance is ~0) is unstable under explicit Euler (the max_stiffness docstring); the
# controller warns for each such point, and the search judges them by their cost like the others (the chosen
# ratio, 0.64, is stable), so the warning is silenced here rather than printed per grid point
warnings.filterwarnings("ignore", message="InverseCovarianceController: with damping_ratio", category=UserWarning)
from promp_gym.tasks.via_point.batch import rollout_batch
from promp_gym.tasks.via_point.demonstrator import LQRDemonstrator
from promp_gym.tasks.via_point.env import COMBINATION_VIA_POINTS, DEFAULT_VIA_POINTS, ViaPointEnv

ENV_ID = "promp_gym/ViaPoint-v0"
PROMP = {"n_basis": 40, "width_factor": 1.5, "ridge": 1e-12, "jerk_weight": 1e-13}
CONTROLLER = {"regularization": [1e-5, 1e-3], "discretization": "exact"}
DMP_FIXED = {"n_basis": 40, "alpha_x": 3.0, "width_factor": 1.5}
GRIDS = {
    "dmp": {"stiffness": np.logspace(1, 4, 13), "damping_ratio": np.array([0.35, 0.5, 0.7, 1.0, 1.4])},
    "inv_cov": {"scale": np.logspace(-3, 2, 11), "damping_ratio": np.array([0.35, 0.5, 0.7, 1.0, 1.4])},
    "model_free_gaussian": {"regularization": np.logspace(-12, 0, 13)},
}
TARGETS = {("reproduction", "promp_jerk"): 1.10, ("reproduction", "promp_ridge"): 1.15,
           ("combination", "promp"): 1.625}
THESIS = {  # Table 2.2 (mean cost), for the printed comparison
    "reproduction": {"optimal": 2.07e4, "model_free_gaussian": 2.25e4, "promp_jerk": 2.29e4,
                     "promp_ridge": 2.35e4, "dmp": 5.16e4, "inv_cov": 7.36e4},
    "combination": {"optimal": 3.36e4, "promp": 5.46e4, "inv_cov": 6.54e4, "dmp": 208e4},
}
SEED_OFFSETS = {"demos": 10000, "combination_demos": 5000, "tuning": 1000000, "evaluation": 2000000,
                "controller": 3000000, "tuning_controller": 4000000}


def seed_ranges(trials: int, demos: int, seed: int = 0) -> dict:
    """The seeds of each kind over ``trials`` trials, ``name -> (first, last)`` (inclusive).

    Trial ``i`` records its demonstrations with episode seeds ``seed + 10000 (i + 1) + j`` and
    ``seed + 10000 (i + 1) + 5000 + j`` (``j < demos``), and uses the plant-noise seeds
    ``seed + 1000000 + i`` (tuning) and ``seed + 2000000 + i`` (evaluation) and the controller
    seeds ``seed + 3000000 + i`` (evaluation) and ``seed + 4000000 + i`` (tuning).
    """
    o, last = SEED_OFFSETS, int(trials) - 1
    out = {}
    for i in range(int(trials)):
        base = seed + o["demos"] * (i + 1)
        out[f"demos_trial{i}"] = (base, base + demos - 1)
        out[f"combination_demos_trial{i}"] = (base + o["combination_demos"], base + o["combination_demos"] + demos - 1)
    for name in ("tuning", "evaluation", "controller", "tuning_controller"):
        out[name] = (seed + o[name], seed + o[name] + last)
    return out


def overlapping_seed_ranges(ranges: dict) -> list:
    """Pairs of names in ``ranges`` (from :func:`seed_ranges`) whose seed intervals share a seed."""
    items = sorted(ranges.items(), key=lambda kv: kv[1])
    return [(a, b) for k, (a, (a_lo, a_hi)) in enumerate(items) for b, (b_lo, b_hi) in items[k + 1:]
            if b_lo <= a_hi and a_lo <= b_hi]


# -------------------------------------------------------------- running
def rollouts(controller, env, n, seed, controller_seed):
    """``rollout_batch`` with a controller's ``act``; its noise seeded with ``controller_seed``."""
    rng = np.random.default_rng(controller_seed)
    with np.errstate(over="ignore", invalid="ignore"):
        return rollout_batch(lambda y, t: controller.act(y, t, rng=rng), n, seed=seed, env=env)


def lqr_policy(lqr):
    gains = lqr.gains

    def act(y, t, rng=None, deterministic=False):
        x = np.concatenate([y, np.ones((len(y), 1))], axis=1)
        return x @ gains[min(int(t), len(gains) - 1)].T
    return act


class _Fn:
    def __init__(self, fn):
        self.act = fn


def search(make, grid, env, n, seed, controller_seed, rounds=2):
    """Minimise the mean true cost over a log-spaced grid, then refine locally.

    :param make: ``make(**params) -> controller``.
    :param grid: dict name -> 1-D array of positive candidate values.
    :return: ``(best params, best mean cost, number of evaluations)``.
    """
    names = list(grid)
    cache = {}

    def cost(point):
        key = tuple(round(float(v), 12) for v in point)
        if key not in cache:
            try:
                ctrl = make(**dict(zip(names, point)))
                c = rollouts(ctrl, env, n, seed, controller_seed)["costs"]
                cache[key] = float(np.mean(c)) if np.all(np.isfinite(c)) else np.inf
            except (ValueError, np.linalg.LinAlgError):
                cache[key] = np.inf
        return cache[key]

    best = min(itertools.product(*[grid[k] for k in names]), key=cost)
    steps = [np.median(np.diff(np.log(grid[k]))) if len(grid[k]) > 1 else 0.0 for k in names]
    for _ in range(rounds):
        steps = [s / 2 for s in steps]
        cands = itertools.product(*[[b * np.exp(s * j) for j in (-1, 0, 1)] for b, s in zip(best, steps)])
        best = min(cands, key=cost)
    return {k: float(v) for k, v in zip(names, best)}, cost(best), len(cache)


def summarise(costs_per_trial, success_per_trial, optimal_exact):
    allc = np.concatenate(costs_per_trial)
    means = np.array([c.mean() for c in costs_per_trial])
    out = {"mean": float(allc.mean()), "std": float(allc.std(ddof=1)),
           "standard_error": float(allc.std(ddof=1) / np.sqrt(allc.size)),
           "trial_means": [float(m) for m in means],
           "std_over_trials": float(means.std(ddof=1)) if len(means) > 1 else 0.0,
           "ratio_to_optimal": float(allc.mean() / optimal_exact),
           "ratio_std_over_trials": float((means / optimal_exact).std(ddof=1)) if len(means) > 1 else 0.0,
           "success_rate": float(np.mean(np.concatenate(success_per_trial))),
           "n_reproductions": int(allc.size)}
    return out


# ----------------------------------------------------------------- trial
def run_trial(i, args, envs, lqrs, log):
    seed = args.seed
    demo_seed = seed + SEED_OFFSETS["demos"] * (i + 1)
    tune_seed, eval_seed = seed + SEED_OFFSETS["tuning"] + i, seed + SEED_OFFSETS["evaluation"] + i
    ctrl_seed = seed + SEED_OFFSETS["controller"] + i
    tune_ctrl_seed = seed + SEED_OFFSETS["tuning_controller"] + i    # the search's own controller noise
    n_eval, n_tune = args.reproductions, args.tuning_rollouts
    env, env_c = envs["reproduction"], envs["combination"]
    dt = env.dt
    res = {"reproduction": {}, "combination": {}, "tuned": {"reproduction": {}, "combination": {}}, "extra": {}}

    demos = promp_gym.collect_demonstrations(ENV_ID, args.demos, seed=demo_seed)
    demos_b = promp_gym.collect_demonstrations(ENV_ID, args.demos, seed=demo_seed + SEED_OFFSETS["combination_demos"],
                                               env_kwargs={"via_points": COMBINATION_VIA_POINTS})
    states, actions = np.stack(demos.states()), np.stack(demos.actions())
    mean_a = states.mean(axis=0)
    mean_b = np.stack(demos_b.states()).mean(axis=0)
    d = env.n_dof

    def evaluate(section, name, ctrl, which_env):
        r = rollouts(ctrl, which_env, n_eval, eval_seed, ctrl_seed)
        res[section][name] = (r["costs"], r["success"])

    # ---- reproduction
    evaluate("reproduction", "optimal", _Fn(lqr_policy(lqrs["reproduction"])), env)
    fit = dict(n_basis=PROMP["n_basis"], width_factor=PROMP["width_factor"], ridge=PROMP["ridge"])
    p_ridge = promp_gym.ProMP.fit(demos, regularization="ridge", **fit)
    p_jerk = promp_gym.ProMP.fit(demos, regularization="jerk", jerk_weight=PROMP["jerk_weight"], **fit)
    ctrl_kw = dict(regularization=tuple(CONTROLLER["regularization"]), discretization=CONTROLLER["discretization"])
    evaluate("reproduction", "promp_ridge", ModelBasedController(p_ridge, env.dynamics_model(), **ctrl_kw), env)
    evaluate("reproduction", "promp_jerk", ModelBasedController(p_jerk, env.dynamics_model(), **ctrl_kw), env)

    def tuned(section, name, make, which_env, grid):
        params, tune_cost, n_evals = search(make, grid, which_env, n_tune, tune_seed, tune_ctrl_seed)
        res["tuned"][section][name] = {**params, "tuning_cost": tune_cost, "evaluations": n_evals}
        return make(**params)

    mf = tuned("reproduction", "model_free_gaussian",
               lambda regularization: ModelFreeGaussianController(states, actions, regularization),
               env, GRIDS["model_free_gaussian"])
    evaluate("reproduction", "model_free_gaussian", mf, env)
    dmp = tuned("reproduction", "dmp",
                lambda stiffness, damping_ratio: DMPController(mean_a[:, :d], dt, stiffness, damping_ratio,
                                                               velocities=mean_a[:, d:], **DMP_FIXED),
                env, GRIDS["dmp"])
    evaluate("reproduction", "dmp", dmp, env)
    ic = tuned("reproduction", "inv_cov",
               lambda scale, damping_ratio: InverseCovarianceController(p_ridge, dt, scale, damping_ratio),
               env, GRIDS["inv_cov"])
    evaluate("reproduction", "inv_cov", ic, env)
    ic_noff = tuned("reproduction", "inv_cov_no_feedforward",
                    lambda scale, damping_ratio: InverseCovarianceController(p_ridge, dt, scale, damping_ratio,
                                                                             feedforward=False),
                    env, GRIDS["inv_cov"])
    r = rollouts(ic_noff, env, n_eval, eval_seed, ctrl_seed)
    res["extra"]["inv_cov_no_feedforward"] = (r["costs"], r["success"])

    # ---- combination
    evaluate("combination", "optimal", _Fn(lqr_policy(lqrs["combination"])), env_c)
    p_b = promp_gym.ProMP.fit(demos_b, regularization="ridge", **fit)
    p_comb = promp_gym.ProMP.product([p_ridge, p_b])
    # how far the product's own mean passes from the four via-points (the controller reproduces it)
    vias = tuple(DEFAULT_VIA_POINTS) + tuple(COMBINATION_VIA_POINTS)
    comb_mean, _ = p_comb.state_distribution(np.array([t / env_c.duration for t, _ in vias]))
    res["product_mean_via_miss"] = [float(comb_mean[k, 0] - q) for k, (_, q) in enumerate(vias)]
    evaluate("combination", "promp", ModelBasedController(p_comb, env_c.dynamics_model(), **ctrl_kw), env_c)

    def make_dmp_comb(stiffness, damping_ratio):
        parts = [DMPController(m[:, :d], dt, stiffness, damping_ratio, velocities=m[:, d:], **DMP_FIXED)
                 for m in (mean_a, mean_b)]
        return DMPController.combine(parts)
    evaluate("combination", "dmp", tuned("combination", "dmp", make_dmp_comb, env_c, GRIDS["dmp"]), env_c)
    evaluate("combination", "inv_cov",
             tuned("combination", "inv_cov",
                   lambda scale, damping_ratio: InverseCovarianceController(p_comb, dt, scale, damping_ratio),
                   env_c, GRIDS["inv_cov"]), env_c)
    log(f"trial {i + 1}/{args.trials}: demo seeds {demo_seed} / {demo_seed + SEED_OFFSETS['combination_demos']}, "
        + ", ".join(f"{k} {np.mean(v[0]) / lqrs['reproduction'].expected_cost:.3f}"
                    for k, v in res["reproduction"].items()))
    return res


# ------------------------------------------------------------------ main
def format_table(out) -> str:
    lines = [f"{'section':<13}{'controller':<22}{'mean cost':>12}{'std':>11}{'std/trials':>12}"
             f"{'x optimal':>11}{'thesis x':>10}{'target':>9}{'success':>9}"]
    for section in ("reproduction", "combination"):
        opt = out[section]["optimal"]
        for name, e in out[section].items():
            th = THESIS[section].get(name)
            th_ratio = f"{th / THESIS[section]['optimal']:.3f}" if th else "-"
            tgt = TARGETS.get((section, name))
            tgt_s = "-" if tgt is None else (f"<={tgt:g} " + ("ok" if e["ratio_to_optimal"] <= tgt else "MISS"))
            lines.append(f"{section:<13}{name:<22}{e['mean']:>12.1f}{e['std']:>11.1f}{e['std_over_trials']:>12.1f}"
                         f"{e['ratio_to_optimal']:>11.3f}{th_ratio:>10}{tgt_s:>9}{e['success_rate']:>9.3f}")
        lines.append(f"{'':<13}{'(exact optimal)':<22}{opt['exact_expected_cost']:>12.1f}"
                     f"  measured - exact = {opt['mean'] - opt['exact_expected_cost']:+.1f} "
                     f"({opt['z_score']:+.2f} SE, {'agrees' if opt['agrees_with_exact'] else 'DISAGREES'})")
    for name, e in out.get("extra", {}).get("reproduction", {}).items():
        lines.append(f"{'extra':<13}{name:<22}{e['mean']:>12.1f}{e['std']:>11.1f}{e['std_over_trials']:>12.1f}"
                     f"{e['ratio_to_optimal']:>11.3f}{'-':>10}{'-':>9}{e['success_rate']:>9.3f}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, help="output file")
    ap.add_argument("--trials", type=int, default=None, help="trials with regenerated demonstrations (10)")
    ap.add_argument("--reproductions", type=int, default=None,
                    help="evaluation episodes per controller and trial (1000)")
    ap.add_argument("--demos", type=int, default=200, help="demonstrations per task and trial (200)")
    ap.add_argument("--tuning-rollouts", type=int, default=None, help="episodes per candidate in the searches (500)")
    ap.add_argument("--seed", type=int, default=0, help="base seed (0)")
    ap.add_argument("--quick", action="store_true", help="2 trials, 200 reproductions, 200 tuning rollouts")
    args = ap.parse_args(argv)
    defaults = (2, 200, 200) if args.quick else (10, 1000, 500)
    args.trials = defaults[0] if args.trials is None else args.trials
    args.reproductions = defaults[1] if args.reproductions is None else args.reproductions
    args.tuning_rollouts = defaults[2] if args.tuning_rollouts is None else args.tuning_rollouts
    for name in ("trials", "reproductions", "demos", "tuning_rollouts"):
        if getattr(args, name) < (2 if name == "demos" else 1):
            ap.error(f"--{name.replace('_', '-')} must be >= {2 if name == 'demos' else 1}, got {getattr(args, name)}")
    if args.demos > SEED_OFFSETS["combination_demos"]:
        ap.error(f"--demos must be <= {SEED_OFFSETS['combination_demos']} (seed ranges would overlap)")
    clash = overlapping_seed_ranges(seed_ranges(args.trials, args.demos, args.seed))
    if clash:
        a, b = clash[0]
        ap.error(f"--trials {args.trials} with --demos {args.demos}: the seeds of {a} and {b} would overlap "
                 f"(SEED_OFFSETS {SEED_OFFSETS}); use fewer trials or demonstrations")

    start = time.perf_counter()
    envs = {"reproduction": ViaPointEnv(via_points=DEFAULT_VIA_POINTS),
            "combination": ViaPointEnv(via_points=tuple(DEFAULT_VIA_POINTS) + tuple(COMBINATION_VIA_POINTS))}
    lqrs = {k: LQRDemonstrator(e) for k, e in envs.items()}

    def log(msg):
        print(f"[{time.perf_counter() - start:6.1f} s] {msg}", flush=True)

    trials = [run_trial(i, args, envs, lqrs, log) for i in range(args.trials)]

    out = {"reproduction": {}, "combination": {}, "extra": {"reproduction": {}}}
    for section in ("reproduction", "combination"):
        exact = lqrs[section].expected_cost
        for name in trials[0][section]:
            e = summarise([t[section][name][0] for t in trials], [t[section][name][1] for t in trials], exact)
            tuned = [t["tuned"][section].get(name) for t in trials]
            if tuned[0] is not None:
                e["tuned"] = tuned
            if (section, name) in TARGETS:
                e["target_ratio"] = TARGETS[(section, name)]
                e["meets_target"] = bool(e["ratio_to_optimal"] <= TARGETS[(section, name)])
            if name == "optimal":
                e["exact_expected_cost"] = exact
                e["z_score"] = (e["mean"] - exact) / e["standard_error"]
                e["agreement_tolerance_se"] = 3.0
                e["agrees_with_exact"] = bool(abs(e["z_score"]) <= 3.0)
            out[section][name] = e
    misses = [t["product_mean_via_miss"] for t in trials]
    out["combination"]["promp"]["product_mean_via_miss"] = {
        "per_trial": misses, "via_points": [list(v) for v in tuple(DEFAULT_VIA_POINTS) + tuple(COMBINATION_VIA_POINTS)],
        "abs_min": float(np.min(np.abs(misses))), "abs_max": float(np.max(np.abs(misses))),
        "abs_median": float(np.median(np.abs(misses)))}
    exact = lqrs["reproduction"].expected_cost
    for name in trials[0]["extra"]:
        e = summarise([t["extra"][name][0] for t in trials], [t["extra"][name][1] for t in trials], exact)
        e["tuned"] = [t["tuned"]["reproduction"][name] for t in trials]
        out["extra"]["reproduction"][name] = e
    wall = time.perf_counter() - start
    env = envs["reproduction"]
    out["settings"] = {
        "env_id": ENV_ID,
        "env": {"n_dof": env.n_dof, "dt": env.dt, "duration": env.duration, "noise_std": env.noise_std,
                "via_weight": env.via_weight, "action_cost": env.action_cost, "tolerance": env.tolerance,
                "via_points": [list(v) for v in DEFAULT_VIA_POINTS],
                "combination_via_points": [list(v) for v in COMBINATION_VIA_POINTS]},
        "trials": args.trials, "reproductions": args.reproductions, "demos": args.demos,
        "tuning_rollouts": args.tuning_rollouts, "seed": args.seed, "quick": bool(args.quick),
        "seed_offsets": SEED_OFFSETS,
        "promp": PROMP, "promp_combination_regularization": "ridge", "controller": CONTROLLER,
        "dmp_fixed": DMP_FIXED,
        "search_grids": {k: {n: [float(x) for x in v] for n, v in g.items()} for k, g in GRIDS.items()},
        "search_refinement_rounds": 2,
        "thesis_table_2_2": THESIS,
        "wall_time_s": wall,
        "python": sys.version.split()[0], "numpy": np.__version__, "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
    }
    folder = os.path.dirname(os.path.abspath(args.json))
    os.makedirs(folder, exist_ok=True)
    atomic_write_json(args.json, out, indent=2)
    print(format_table(out))
    print(f"wall time {wall:.1f} s; wrote {args.json}")
    return out


if __name__ == "__main__":
    main()
