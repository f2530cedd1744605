#!/usr/bin/env python
"""Contextual episodic REPS on robot hockey over the whole table range (issue 5, point 5).

Start: the angle-conditioned ProMP (f) of Fig. 2.12 (thesis Sec. 2.5.5, Eq. 2.23), fitted with
``ContextualProMP.fit`` on the task's angle demonstration set (10 shots at angles uniform in
[-20, 20] degrees at 1.5 m, ``collect_demonstration_sets(..., names=["angle"], seed=--demo-seed)``)
with the demonstrations' resting angles as the context, 15 Gaussian bases per joint (as in
``scripts/bench_hockey.py``), run by the model-based stochastic feedback controller (Sec. 2.4.4).
The policy (:class:`promp_gym.policy.ProMPPolicy`, what SB3 and ``refine`` drive through the
observations) closes the controller's loop on the measured arm state with the regularised gains,
the earlier execution of ``scripts/bench_hockey.py``; that script now runs the primitives on the
env's tracked reference (its docstring), which the observation does not carry.

Task: ``promp_gym/Hockey-v0`` with target angles uniform over the whole table range,
[-30, 30] degrees (the scene's marked shooting lines; the demonstrations cover [-20, 20]), at the
angle set's distance of 1.5 m; success is the env's test (angle within 3 degrees and distance
within 0.1 m); the return is the env's reward, ``-((angle error / 3 deg)^2 + (distance error /
0.1 m)^2)``.

Refinement (thesis Sec. 5.2): :func:`promp_gym.rl.refine` with ``algorithm="contextual_reps"``
(:class:`promp_gym.rl.optimizers.ContextualREPS`, Kupcsik et al. 2013: a linear-Gaussian
upper-level policy ``a ~ N(b + A phi(s), Sigma)`` over the whitened weight offset ``a`` around the
conditioned ProMP's mean for the episode's target angle ``s``).  Each rollout draws its own target
(seeded ``SeedSequence([seed, iteration, j])``); the success of the upper-level mean is evaluated
before refinement and every ``--eval-every`` iterations on ``--eval-episodes`` fixed targets
(seeds ``SeedSequence([seed, 1000003, k])``, a stream disjoint from the training rollouts; the
script checks that no evaluation seed is a training seed).

Settings and why (all options; the defaults are the measured run's):

* ``--context-features rbf`` (default; ``phi(s) = [s, b_1(s), ..., b_7(s)]``, :mod:`promp_gym.policy`):
  normalised Gaussian radial bases over the angle, ``--rbf-centres 7`` centres evenly over the
  table range [-30, 30] degrees (one every 10 degrees, so that two or three centres lie inside a
  seed's demonstrated angles, [-19.3, 11.2] for seed 0 and [-19.3, 3.3] for seed 1) with standard
  deviation ``--rbf-width 1`` centre spacing (10 degrees; neighbours one standard deviation apart,
  the default of the phase basis).  Why: the earlier ``quadratic`` features (``[s, s^2]``, the
  first row of the table below) trade the centre against the edges, since one global map carries
  every correction (diagnosis below); a gain column of ``b_k`` moves the primitive only near centre
  ``k`` (the +30 degree function is below 0.005 at 0 degrees).  The ``s`` column holds the fitted
  Eq. 2.23 map and the ``b`` columns start at zero, so the start is exactly the conditioned ProMP
  (the measured "before" row is shot for shot that of the quadratic run).  The REPS baseline is
  linear in ``phi``, so it is localised too.
* ``--entropy-gamma 0.99``: MORE's entropy bound (Abdolmaleki et al., NIPS 2015;
  ``ContextualREPS(entropy_gamma=...)``): the entropy of the search distribution may fall per
  update by at most 1 % of its distance to that of ``N(., min_std^2 I)``, ``--min-std 1e-3``; over
  the 50 updates the geometric mean of the search standard deviations can fall from 1.5 to no less
  than 0.083.  Why: without it the search collapsed (quadratic run: 1.5 -> 0.013-0.38; rbf pilot
  p1 below: 0.03-0.2 after 25 updates) while the mean still had several standard deviations to go.
  On the edge bandit of ``tests/rl/test_contextual_rbf.py`` (the optimum departs from the centre's
  by 3.2 near +30 only; 50 updates) the worst error of the mean was 0.37-2.5 without the bound and
  0.06-0.23 with gamma 0.99 (seeds 0-4).  ``0`` switches the bound off.
* ``--n-components 8``: search the 8 leading principal directions of the conditioned weight
  covariance, its rank (10 demonstrations minus the 2 fitted coefficients of the context map); the
  other 97 of the 105 directions carry only the fit's prior (eigenvalue 1e-7 against 1e-4 to
  4e-3).
* ``--batch-size 40``, ``--epsilon 0.5``, ``--n-reuse 2``, ``--initial-std 1.5``: 50 REPS updates in
  2,000 episodes, each with the last two batches (80 samples).  The first quadratic pilot
  (demonstration seed 1, seed 1) used epsilon 1 with one batch per update: the search standard
  deviation fell from 1.5 to 0.57 in 5 updates; on the quadratic contextual bandit of
  ``tests/rl/test_contextual.py`` epsilon 0.5 with two reused batches reached the optimum for all of
  seeds 0-4.  1.5 whitened standard deviations because the needed correction is several
  demonstration standard deviations (diagnosis).  Kept unchanged for the rbf run.
* ``--residual-dof`` (off): counts the regression's coefficients in the unbiased residual
  covariance (``ContextualREPS(residual_dof=...)``).  On the edge bandit of
  ``tests/rl/test_contextual_rbf.py`` it slowed the collapse only a little, and it has no effect
  while the entropy bound binds (a scalar factor either way); not piloted on hockey.

Pilot for the rbf run (demonstration seed 1, refinement seed 1, 60 evaluation targets, of which 18
inside that seed's demonstrated angles [-19.3, 3.3] degrees; rbf features as above; one worker
each, two pilots at a time; curves in ``scripts/results/bench_hockey_rl_rbf_pilot.json``).  Success
of the upper-level mean (inside / outside the demonstrated angles) at 0, 200, 400, 600 episodes:

===================================  ============================================  ===============
pilot                                success at 0, 200, 400, 600 (800, 1000) ep.   return at 600
===================================  ============================================  ===============
quadratic, no bound (earlier pilot)  31, -, 34, - (33) / 60                        -
p1 rbf, no bound                     31, 40, 40, 43 (41, 41); 600: 17 / 26         -6.95
p2 rbf, min_std 0.3 (0.2 x initial)  31, 40, 40, 43 (41, 39); 600: 17 / 26         -10.5
p3 rbf, entropy_gamma 0.99           31, 40, 45, 49; 600: 18 / 31                  -1.20
p4 rbf, entropy_gamma 0.98           31, 44, 43, 43; 600: 17 / 26                  -4.67
===================================  ============================================  ===============

The rule, written down before p3 and p4 ended: the highest success at 600 episodes (the budget
all four reached; p3 and p4 were stopped there to free the cores for the measurement), ties within
two shots going to the one whose search is still widest.  p3 won by six shots and with the best
return (search standard deviations at 600 episodes: p3 0.24-1.5, p4 0.15-0.77, p1 0.03-0.2 at
1,000), so the measurement ran rbf + ``entropy_gamma 0.99``; nothing else was changed.

Results (measurement: demonstration seed 0, refinement seed 0, 100 evaluation targets, 2,000
episodes, ``--n-envs 2`` on the 2-core machine shared with another job; stored in
``scripts/results/bench_hockey_rl.json`` and ``.png``, the earlier quadratic run in
``scripts/results/bench_hockey_rl_quadratic.json`` and ``.png``).  Reproduce the rbf row with
``OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/bench_hockey_rl.py --json OUT.json --png OUT.png``
(12 min) and the quadratic row with ``... --context-features quadratic --entropy-gamma 0`` (21 min;
its first three updates checked bit-identical with the earlier code):

==============================  =============  ===================  ==============================  ============
                                success        Wilson 95 % CI       demonstrated angles / outside   mean return
==============================  =============  ===================  ==============================  ============
before (0 ep.)                  53 / 100       43-62 %              52 / 56, 1 / 44                 -4.45
quadratic, after 2,000 ep.      58 / 100       48-67 %              47 / 56, 11 / 44                -7.39
rbf + entropy bound, 2,000 ep.  65 / 100       55-74 %              51 / 56, 14 / 44                -5.01
==============================  =============  ===================  ==============================  ============

Learning curve of the rbf run (success of the upper-level mean at 0, 400, ..., 2,000 episodes):
53, 63, 66, 67, 71, 65 %; inside / outside the demonstrated angles [-19.3, 11.2] degrees: 52/1,
52/11, 51/15, 52/15, 51/20, 51/14; mean return -4.45, -5.18, -9.53, -7.72, -5.31, -5.01.  732 s wall
time, no unstable rollouts.  So: +12 percentage points in 2,000 episodes (quadratic: +5).  The
Wilson intervals of before and after still overlap (43-62 % and 55-74 %); on the same 100 targets
the change is 17 shots gained and 5 lost, an exact two-sided McNemar p = 0.017 (:func:`paired_change`
of the first and last evaluation's ``eval_successes``, ``paired_change`` in the JSON of later runs;
``tests/scripts/test_bench_hockey_rl.py`` recomputes it from the shipped JSON's curve).  By angle (before
-> after, of n; :func:`successes_by_angle`, ``by_angle`` in the JSON of later runs, recomputed by the same
test): [-30, -20) 1 -> 6 of 11, [-20, -10) 21 -> 24 of 24, [-10, 0) 12 -> 10 of 12,
[0, 10) 17 -> 14 of 17, [10, 20) 2 -> 10 of 20, [20, 30] 0 -> 1 of 16.

Diagnosis.  (1) The needed correction is far: the demonstrator's noise-free strike at +30 degrees
differs from the conditioned mean by 9.3 whitened standard deviations within the 8-D subspace
(87 % of the difference lies in it; +25 deg: 6.7, -30 deg: 3.3, 0 deg: 0.7).  (2) Quadratic run:
the search covariance collapsed (1.5 -> 0.013-0.38 in 50 updates) and the one global map
``b + A [s, s^2]`` traded the inside against the outside (it moved the mean 3.1 units at 0
degrees; five inside shots lost).  (3) rbf run: the inside held (52 -> 51 of 56) while the outside
gained more (1 -> 14 of 44), with the largest gains where the correction is moderate (-30 to -20 and
+10 to +20 degrees).  The far positive edge, [20, 30] degrees, still fails (1 of 16) although its
returns improved (median of those 16 shots -17.2 -> -10.5; three shots worse than -45): the mean moved
6.2 and 10.6 units at +25 and +30 degrees, about the needed distance, but not precisely enough for
the 3 degree / 0.1 m test.  The entropy bound was binding at the end: the final search standard
deviations are 0.014-0.68 (geometric mean 0.084, the bound's floor after 50 updates), so by then
the search was narrow again.  Locality did not stop the centre from drifting: the mean moved 4.0 units at 0
degrees, the sampling noise of the local weighted fits (about 11 of the 80 samples fall near each
centre) rather than a systematic trade-off, which cost five shots in [-10, 10) (29 -> 24 of 29;
[-20, -10) gained three).  The dip from 71 % (1,600 episodes) to 65 % (2,000) is probably of that
kind (not examined).  Next steps, not tried here: a slower entropy
decay or a larger budget for the far edge, more samples per update (or a ridge towards the previous
gain in the rbf columns) against the drift, and a step-size-controlled optimiser.

Usage::

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/bench_hockey_rl.py --json OUT.json [--png OUT.png]
        [--demo-seed 0] [--seed 0] [--episodes 2000] [--n-envs 2] [--quick] ...

``--quick`` runs 2 updates of 4 episodes and 4 evaluation episodes (smoke test).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from promp_gym.files import atomic_savefig, atomic_write_json  # noqa: E402
from promp_gym.evaluation import wilson_interval  # noqa: E402
from promp_gym.experiments.hockey_rl import TABLE_ANGLE_RANGE, conditioned_policy  # noqa: E402
from promp_gym.policy import RBF_CENTRES, RBF_WIDTH  # noqa: E402
from promp_gym.rl import refine  # noqa: E402
from promp_gym.rl.refine import episode_seed  # noqa: E402
from promp_gym.tasks import TASKS  # noqa: E402

#: the defaults of this script are `promp-gym train promp_gym/Hockey-v0`'s settings (one source)
TRAIN = TASKS["promp_gym/Hockey-v0"]["train"]
OPT = TRAIN["optimizer_kwargs"]["contextual_reps"]


def paired_change(before, after) -> dict:
    """Shot-by-shot change between two evaluations on the same targets (thesis Sec. 5.2 refinement).

    ``before`` and ``after`` are per-target success flags in the same order; ``gained`` counts the
    targets that failed before and succeed after, ``lost`` the reverse, and ``mcnemar_p`` is the
    exact two-sided McNemar test of ``gained`` against ``lost`` (binomial, p = 1/2, on the
    ``gained + lost`` discordant targets; 1 when there are none).
    """
    b, a = np.asarray(before, dtype=bool), np.asarray(after, dtype=bool)
    if b.shape != a.shape or b.ndim != 1:
        raise ValueError(f"before and after must be flags for the same targets, got shapes {b.shape} and {a.shape}")
    from scipy.stats import binomtest

    gained, lost = int(np.sum(~b & a)), int(np.sum(b & ~a))
    n = gained + lost
    return {"gained": gained, "lost": lost, "both": int(np.sum(b & a)), "neither": int(np.sum(~b & ~a)),
            "mcnemar_p": float(binomtest(gained, n, 0.5).pvalue) if n else 1.0}


#: edges (degrees) of the angle bins of the docstring's before/after split
ANGLE_BINS = (-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0)


def successes_by_angle(before, after, contexts, edges=ANGLE_BINS) -> list:
    """Per angle bin ``[edges[i], edges[i+1])`` (the last one closed): the targets in it (``n``) and
    how many succeeded ``before`` and ``after`` (per-target flags in the order of ``contexts``,
    ``contexts[:, 0]`` the angles)."""
    s = np.asarray(contexts, dtype=float)[:, 0]
    b, a = np.asarray(before, dtype=bool), np.asarray(after, dtype=bool)
    rows = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        inside = (s >= lo) & ((s <= hi) if i == len(edges) - 2 else (s < hi))
        rows.append({"low": float(lo), "high": float(hi), "n": int(inside.sum()),
                     "before": int(b[inside].sum()), "after": int(a[inside].sum())})
    return rows


def _summary(row, contexts, demo_range):
    """One evaluation's success, its Wilson 95 % interval and the split of the targets inside and
    outside the demonstrated angles ``demo_range`` (closed interval; ``contexts[:, 0]`` the angles)."""
    succ = np.asarray(row["eval_successes"], dtype=bool)
    s = np.asarray(contexts, dtype=float)[:, 0]
    inside = (s >= demo_range[0]) & (s <= demo_range[1])
    k, n = int(succ.sum()), int(succ.size)
    lo, hi = wilson_interval(k, n)
    out = {"episodes": row["episodes"], "successes": k, "n": n, "success_rate": k / n, "wilson95": [lo, hi],
           "mean_return": row["eval_return"]}
    for name, mask in (("inside_demonstrated", inside), ("outside_demonstrated", ~inside)):
        m = int(mask.sum())
        out[name] = {"n": m, "successes": int(succ[mask].sum()),
                     "success_rate": float(succ[mask].mean()) if m else None}
    return out


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = result["curve"]
    evals = [c for c in curve if c.get("eval_success") is not None]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    ep = np.array([c["episodes"] for c in evals])
    n = len(evals[0]["eval_successes"])
    ci = np.array([wilson_interval(int(sum(c["eval_successes"])), n) for c in evals])
    sr = np.array([c["eval_success"] for c in evals])
    axes[0].errorbar(ep, 100 * sr, yerr=100 * np.abs(ci.T - sr), fmt="o-", capsize=3)
    axes[0].set_xlabel("training episodes")
    axes[0].set_ylabel("success of the mean policy [%]")
    axes[0].set_title(f"{n} evaluation targets, Wilson 95 % CI", fontsize=9)
    axes[0].set_ylim(-2, 102)
    axes[1].plot(ep, [c["eval_return"] for c in evals], "o-", label="evaluation (mean policy)")
    batch = [c for c in curve if c.get("batch_return") is not None]
    axes[1].plot([c["episodes"] for c in batch], [c["batch_return"] for c in batch], ".", alpha=0.5,
                 label="training batch (samples)")
    axes[1].set_xlabel("training episodes")
    axes[1].set_ylabel("mean return")
    axes[1].legend(loc="lower right", fontsize=8)
    s = np.asarray(result["eval_contexts"])[:, 0]
    lo, hi = result["settings"]["demonstrated_range"]
    axes[2].axvspan(lo, hi, color="0.9", zorder=0, label="demonstrated angles")
    for row, colour, label, dy in ((evals[0], "tab:red", "before", 0.03), (evals[-1], "tab:green", "after", -0.03)):
        axes[2].scatter(s, np.asarray(row["eval_successes"]) + dy, s=12, color=colour, zorder=2,
                        label=f"{label} ({row['episodes']} episodes)")
    axes[2].set_xlim(TABLE_ANGLE_RANGE[0] - 1, TABLE_ANGLE_RANGE[1] + 1)
    axes[2].set_ylim(-0.5, 1.5)
    axes[2].set_yticks([0, 1], ["miss", "success"])
    axes[2].set_xlabel("target angle [deg]")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"contextual REPS on Hockey-v0, targets in [{TABLE_ANGLE_RANGE[0]:g}, {TABLE_ANGLE_RANGE[1]:g}] deg "
                 f"at 1.5 m (demo seed {result['settings']['demo_seed']}, seed {result['settings']['seed']}; "
                 f"{result['settings'].get('context_features', 'quadratic')} features, entropy bound "
                 f"{result['settings'].get('entropy_gamma') or 'none'})")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT", help="write the results and the learning curve here")
    ap.add_argument("--png", metavar="PNG", help="also draw the learning curve")
    ap.add_argument("--demo-seed", type=int, default=0, help="seed of the angle demonstration set (default 0)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the refinement and its evaluation (default 0)")
    ap.add_argument("--episodes", type=int, default=TRAIN["episodes"],
                    help=f"training episodes (default {TRAIN['episodes']})")
    ap.add_argument("--batch-size", type=int, default=TRAIN["batch_size"]["contextual_reps"],
                    help=f"episodes per REPS update (default {TRAIN['batch_size']['contextual_reps']})")
    ap.add_argument("--eval-episodes", type=int, default=100, help="evaluation targets (default 100)")
    ap.add_argument("--eval-every", type=int, default=TRAIN["eval_every"],
                    help=f"evaluate every this many updates (default {TRAIN['eval_every']})")
    ap.add_argument("--epsilon", type=float, default=OPT["epsilon"], help=f"REPS KL bound (default {OPT['epsilon']:g})")
    ap.add_argument("--n-reuse", type=int, default=OPT["n_reuse"],
                    help=f"batches reused per REPS update (default {OPT['n_reuse']})")
    ap.add_argument("--initial-std", type=float, default=TRAIN["initial_std"],
                    help=f"initial search std, whitened (default {TRAIN['initial_std']:g})")
    ap.add_argument("--n-components", type=int, default=TRAIN["n_components"],
                    help=f"principal directions searched (default {TRAIN['n_components']})")
    ap.add_argument("--context-features", default=TRAIN["context_features"], choices=("linear", "quadratic", "rbf"),
                    help=f"features phi(s) of the upper-level mean (default {TRAIN['context_features']})")
    ap.add_argument("--rbf-centres", type=int, default=RBF_CENTRES,
                    help=f"rbf features: centres evenly over the table range (default {RBF_CENTRES})")
    ap.add_argument("--rbf-width", type=float, default=RBF_WIDTH,
                    help=f"rbf features: standard deviation in centre spacings (default {RBF_WIDTH:g})")
    ap.add_argument("--min-std", type=float, default=OPT["min_std"],
                    help=f"floor of the search standard deviation, whitened (default {OPT['min_std']:g}, the "
                         "optimiser's)")
    ap.add_argument("--entropy-gamma", type=float, default=OPT["entropy_gamma"],
                    help=f"MORE's entropy bound H_new >= gamma (H_old - H0) + H0 per update (default "
                         f"{OPT['entropy_gamma']:g}; 0 switches it off)")
    ap.add_argument("--residual-dof", action="store_true",
                    help="count the regression's coefficients in the unbiased residual covariance")
    ap.add_argument("--n-envs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out-dir", help="checkpoints and curve.json/png of the run (resumable with --resume)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out-dir")
    ap.add_argument("--save-policy", metavar="NPZ", help="write the refined contextual policy here")
    ap.add_argument("--quick", action="store_true", help="2 updates of 4 episodes, 4 evaluation targets (smoke test)")
    args = ap.parse_args(argv)
    for name in ("episodes", "batch_size", "eval_episodes", "eval_every", "n_components", "n_envs", "n_reuse",
                 "rbf_centres"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    if not 0 <= args.entropy_gamma <= 1:
        ap.error(f"--entropy-gamma must be in [0, 1] (0: no bound), got {args.entropy_gamma}")
    entropy_gamma = args.entropy_gamma or None
    for name in ("rbf_width", "min_std"):
        if not (np.isfinite(getattr(args, name)) and getattr(args, name) > 0):
            ap.error(f"--{name.replace('_', '-')} must be a positive number, got {getattr(args, name)}")
    if args.rbf_centres < 2:
        ap.error(f"--rbf-centres must be >= 2, got {args.rbf_centres}")
    if args.quick:
        args.episodes, args.batch_size, args.eval_episodes, args.eval_every = 8, 4, 4, 1
    t0 = time.perf_counter()
    policy, demo_info = conditioned_policy(seed=args.demo_seed, context_features=args.context_features,
                                           rbf_centres=args.rbf_centres, rbf_width=args.rbf_width)
    demonstrated = [float(min(demo_info["demo_angles"])), float(max(demo_info["demo_angles"]))]
    n_iter = -(-args.episodes // args.batch_size)
    train_seeds = {episode_seed(args.seed, i, j) for i in range(n_iter) for j in range(args.batch_size)}
    eval_seeds = {episode_seed(args.seed, 1_000_003, k) for k in range(args.eval_episodes)}
    if train_seeds & eval_seeds:
        raise RuntimeError(f"evaluation seeds {sorted(train_seeds & eval_seeds)} are also training seeds")
    res = refine(policy, algorithm="contextual_reps", episodes=args.episodes, n_envs=args.n_envs, seed=args.seed,
                 batch_size=args.batch_size, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                 out_dir=args.out_dir, resume=args.resume, progress=False, n_components=args.n_components,
                 initial_std=args.initial_std,
                 optimizer_kwargs={"epsilon": args.epsilon, "n_reuse": args.n_reuse, "min_std": args.min_std,
                                   "entropy_gamma": entropy_gamma, "residual_dof": args.residual_dof})
    evals = [c for c in res.curve if c.get("eval_success") is not None]
    contexts = res.provenance["eval_contexts"]
    before, after = _summary(evals[0], contexts, demonstrated), _summary(evals[-1], contexts, demonstrated)
    change = paired_change(evals[0]["eval_successes"], evals[-1]["eval_successes"])
    by_angle = successes_by_angle(evals[0]["eval_successes"], evals[-1]["eval_successes"], contexts)
    settings = {"demo_seed": args.demo_seed, "seed": args.seed, "episodes": args.episodes,
                "batch_size": args.batch_size, "eval_episodes": args.eval_episodes, "eval_every": args.eval_every,
                "epsilon": args.epsilon, "n_reuse": args.n_reuse, "initial_std": args.initial_std, "n_components": args.n_components,
                "context_features": args.context_features, "context_feature_params": policy.context_feature_params,
                "min_std": args.min_std, "entropy_gamma": entropy_gamma, "residual_dof": args.residual_dof,
                "n_envs": args.n_envs, "quick": bool(args.quick),
                "table_angle_range": list(TABLE_ANGLE_RANGE), "target_distance": 1.5,
                "demonstrated_range": demonstrated, "demo_angles": demo_info["demo_angles"],
                "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in policy.env_kwargs.items()}}
    result = {"env_id": "promp_gym/Hockey-v0", "settings": settings, "before": before, "after": after,
              "improvement": after["success_rate"] - before["success_rate"], "paired_change": change,
              "by_angle": by_angle,
              "learning_curve": [{"episodes": c["episodes"], "success_rate": c["eval_success"],
                                  "mean_return": c["eval_return"]} for c in evals],
              "curve": res.curve, "eval_contexts": contexts, "eval_seeds": res.provenance["eval_seeds"],
              "episodes_used": res.provenance["episodes_used"], "unstable_rollouts": res.provenance["unstable_rollouts"],
              "wall_time_s": time.perf_counter() - t0}
    atomic_write_json(args.json, result, indent=1)
    if args.png:
        plot(result, args.png)
    if args.save_policy:
        res.policy.save(args.save_policy, metadata={"success_rate": after["success_rate"],
                                                    "success_targets": after["n"]})
    for name, r in (("before", before), ("after", after)):
        print(f"{name:6s} ({r['episodes']:5d} episodes): success {r['successes']}/{r['n']} = "
              f"{100 * r['success_rate']:.0f} % (Wilson 95 % CI {100 * r['wilson95'][0]:.0f}-"
              f"{100 * r['wilson95'][1]:.0f} %); inside the demonstrated angles "
              f"{r['inside_demonstrated']['successes']}/{r['inside_demonstrated']['n']}, outside "
              f"{r['outside_demonstrated']['successes']}/{r['outside_demonstrated']['n']}; mean return "
              f"{r['mean_return']:.3g}")
    print(f"improvement {100 * result['improvement']:+.0f} percentage points in {result['episodes_used']} episodes, "
          f"{result['wall_time_s']:.0f} s; same targets: {change['gained']} gained, {change['lost']} lost, "
          f"exact McNemar p = {change['mcnemar_p']:.3g}")
    return result


if __name__ == "__main__":
    main()
