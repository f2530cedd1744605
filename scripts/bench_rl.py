#!/usr/bin/env python
"""Imitation, then RL, against learning from scratch on the harder via-point setting (issue 3).

``python scripts/bench_rl.py --json scripts/results/bench_rl.json`` puts side by side, at the same budget
of 1000 via-point episodes (100,000 environment steps for the step-based methods), median
over seeds 1-5 (demonstration seed 0 was the pilot on which the per-algorithm settings in
``TASKS["promp_gym/ViaPoint-v0"]["train"]`` were chosen, so it is not used here):

``<algo>-imitation``  PoWER / episodic REPS / CMA-ES (``promp_gym.rl.refine``, ``start="imitation"``)
                      from the imitation policy fitted on 200 biased demonstrations (the
                      demonstrator aims 0.1 above both via-points), demonstration seed ``1000 * seed``.
``<algo>-random``     the same optimiser with ``start="random"``: the search starts at a random
                      point ``a ~ N(0, I)`` in the imitation's whitened coordinates.  That point
                      is ``mu_w + L a``, a *draw from the demonstrations*, executed with the
                      demonstrations' covariance, so this start still uses the demonstrations
                      (the JSON says so: ``uses_demonstrations``).
``<algo>-prior``      the same optimiser with no demonstrations at all: the policy is a ProMP with
                      the task's basis (40 Gaussians, width factor 1.5), weights
                      ``N(0, PRIOR_STD^2 I)`` with ``PRIOR_STD = 0.1`` m (the task's success
                      tolerance: a stated prior, not fitted), ``start="random"`` draws the start
                      from that prior, and the controller reproduces ``N(mean, PRIOR_STD^2 I)``.
``ppo-weights``       PPO on weights (``refine(algorithm="ppo")``) from the imitation policy.
``sb3-ppo``, ``sb3-sac``  Stable-Baselines3 PPO and SAC (``MlpPolicy``, default hyperparameters)
                      from scratch on ``promp_gym/ViaPoint-v0``: actions rescaled from [-1, 1] to
                      +-``a_max`` (the env's own box is +-1e4; ``a_max`` = the largest |u| of 200
                      optimal, unbiased demonstrations, demonstration seed 0, rounded up to the
                      next 10: 100), observations and rewards normalised with ``VecNormalize``;
                      their deterministic policy is evaluated every 5000 steps (50 episodes).

Per method: episodes to 95% success (the first in-training evaluation with 100 episodes on
fixed evaluation seeds that reaches 0.95; resolution: the ask/tell optimisers' batch, <= 20
training episodes, PPO on weights 32, the step-based SB3 methods 50; stated per method) or "not reached", the final success rate and mean return (100 episodes on a seed
stream disjoint from training and from the in-training evaluations), median and per seed;
the imitation policy's own success on the same final-evaluation seeds; the check
"imitation-initialised refinement needs >= 10x fewer episodes than the best from-scratch
method" (from scratch = no demonstrations: ``sb3-*`` and ``*-prior``; it is also given with
the ``*-random`` rows counted as from scratch); and the wall-clock of 1000 refinement
episodes with ``n_envs=1`` and ``n_envs=N`` (and whether both give the same numbers).

SAC is slow on this 2-core machine (about 60-75 environment steps per second with one torch
thread, ~27 min per 100k-step run), so the full run trains it on ``--sac-seeds`` (default 1 2)
at the full budget; the JSON and the table say which seeds were run.  Seeds 3-5 were run
separately (``--methods sb3-sac --sac-seeds 3 4 5 --n-envs 3``,
``scripts/results/bench_rl_sac_seeds345.json``, 36 min): none reaches 95 % and all end at 0 %,
as seeds 1-2 do.

Jobs run in ``--n-envs`` worker processes (default 2, one thread each), longest first; the
JSON is rewritten after every finished job (``"complete": false`` until the end).
``--quick`` (1 seed, 100 episodes, step-based baselines at a few hundred steps) is the smoke
test that ``tests/scripts/test_bench_rl.py`` runs.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread per process: CPU use = number of workers

import numpy as np  # noqa: E402

ENV_ID = "promp_gym/ViaPoint-v0"
TARGET = 0.95
#: largest number of training episodes between two evaluations of a weight-space method.  It was
#: 50 until the refinements from imitation turned out to cross 95% between two evaluations
#: (REPS: 0.84-0.90 after its first 20 episodes): 50 quantised their episodes-to-95% in steps
#: of 50 where the from-scratch rows need hundreds; 20 measures the same quantity more finely.
RESOLUTION = 20
#: whitened prior std (m) of the demonstration-free weight-space baseline
PRIOR_STD = 0.1
#: seed streams: demonstrations 1000*seed + i (i < 200); final evaluation FINAL + 1000*seed + k;
#: in-training evaluation of the step-based methods SB3_EVAL + 1000*seed + k (the weight-space
#: methods use refine's own evaluation stream); seed 0 was the pilot.
DEMO_SEED_FACTOR = 1000
FINAL_EVAL = 20_000_000
SB3_EVAL = 30_000_000
ALGOS = ("power", "reps", "cmaes")
METHODS = tuple(f"{a}-{s}" for s in ("imitation", "random", "prior") for a in ALGOS) + (
    "ppo-weights", "sb3-ppo", "sb3-sac")
FROM_SCRATCH = tuple(f"{a}-prior" for a in ALGOS) + ("sb3-ppo", "sb3-sac")
RANDOM_START = tuple(f"{a}-random" for a in ALGOS)
IMITATION_INIT = tuple(f"{a}-imitation" for a in ALGOS) + ("ppo-weights",)
LABELS = {
    **{f"{a}-imitation": f"{a} from imitation" for a in ALGOS},
    **{f"{a}-random": f"{a} start='random'" for a in ALGOS},
    **{f"{a}-prior": f"{a} prior, no demos" for a in ALGOS},
    "ppo-weights": "PPO on weights (imit.)", "sb3-ppo": "SB3 PPO (steps)", "sb3-sac": "SB3 SAC (steps)",
}


def demo_seed(seed: int) -> int:
    return DEMO_SEED_FACTOR * int(seed)


def final_eval_seed(seed: int) -> int:
    return FINAL_EVAL + DEMO_SEED_FACTOR * int(seed)


# ----------------------------------------------------------------------------- policies
def imitation_policy(seed: int, n_demos: int):
    """The imitation policy of one seed: ``n_demos`` biased demonstrations, the task's fit."""
    import promp_gym
    from promp_gym.pipelines import fit_task
    from promp_gym.tasks import TASKS

    train = TASKS[ENV_ID]["train"]
    demos = promp_gym.collect_demonstrations(ENV_ID, n=n_demos, seed=demo_seed(seed),
                                             demonstrator_kwargs=train["demonstrator_kwargs"])
    policy, _ = fit_task(ENV_ID, demos=demos, eval_episodes=1, seed=demo_seed(seed))
    return policy, demos.success_rate()


def prior_policy():
    """A ProMP policy that uses no demonstration: the task's basis, weights N(0, PRIOR_STD^2 I)."""
    import gymnasium as gym

    from promp_gym.core.basis import GaussianBasis
    from promp_gym.core.promp import ProMP
    from promp_gym.policy import ProMPPolicy
    from promp_gym.tasks import TASKS

    fit = TASKS[ENV_ID]["fit"]
    base = gym.make(ENV_ID).unwrapped
    basis = GaussianBasis(fit["n_basis"], width_factor=fit["width_factor"])
    dim = base.n_dof * basis.n_basis
    promp = ProMP(basis, base.n_dof, np.zeros(dim), PRIOR_STD ** 2 * np.eye(dim), base.duration)
    return ProMPPolicy(promp, ENV_ID, **TASKS[ENV_ID]["controller"])


def optimiser_settings(algo: str, dim: int):
    """(batch size, optimizer kwargs, eval_every) of a weight-space optimiser on ViaPoint."""
    from promp_gym.rl.optimizers import make_optimizer
    from promp_gym.rl.refine import DEFAULT_BATCH
    from promp_gym.tasks import TASKS

    train = TASKS[ENV_ID]["train"]
    batch = train.get("batch_size", {}).get(algo)
    kwargs = dict(train.get("optimizer_kwargs", {}).get(algo, {}))
    popsize = batch or getattr(make_optimizer(algo, dim, seed=0, **kwargs), "required_batch_size", None) \
        or DEFAULT_BATCH
    return batch, kwargs, max(1, RESOLUTION // int(popsize)), int(popsize)


def first_reaching(curve_points, target=TARGET):
    """Episodes at the first evaluation with success >= target (None: not reached)."""
    for ep, succ, _ in curve_points:
        if succ is not None and succ >= target:
            return ep
    return None


# ----------------------------------------------------------------------------- jobs
def run_weight_space(method: str, seed: int, episodes: int, eval_episodes: int, n_demos: int) -> dict:
    from promp_gym.evaluation import evaluate
    from promp_gym.rl import refine
    from promp_gym.rl.refine import EVAL_STREAM, episode_seed

    algo, start = method.split("-")
    t0 = time.perf_counter()
    if start == "prior":
        policy, demo_success = prior_policy(), None
        refine_start = "random"
    else:
        policy, demo_success = imitation_policy(seed, n_demos)
        refine_start = start
    batch, kwargs, eval_every, popsize = optimiser_settings(algo, policy.promp.dim)
    result = refine(policy, ENV_ID, algorithm=algo, episodes=episodes, n_envs=1, seed=seed, batch_size=batch,
                    optimizer_kwargs=kwargs, eval_every=eval_every, eval_episodes=eval_episodes,
                    start=refine_start, progress=False)
    points = [(c["episodes"], c["eval_success"], c["eval_return"]) for c in result.curve
              if c["eval_success"] is not None]
    final = evaluate(result.policy, n_episodes=100, seed=final_eval_seed(seed))
    # the final-evaluation seeds are disjoint from the training and in-training evaluation seeds
    n_iter = result.provenance["iterations"]
    used = {episode_seed(seed, i, 0) for i in range(n_iter)} | {episode_seed(seed, EVAL_STREAM, k)
                                                                for k in range(eval_episodes)}
    final_seeds = set(range(final_eval_seed(seed), final_eval_seed(seed) + 100))
    return {"method": method, "seed": seed, "episodes_to_95": first_reaching(points),
            "final_success": final["success_rate"], "final_return": final["mean_return"],
            "episodes_used": int(result.provenance["episodes_used"]),
            "resolution_episodes": eval_every * popsize, "batch_size": popsize, "eval_every": eval_every,
            "eval_episodes": eval_episodes, "unstable_rollouts": int(result.provenance["unstable_rollouts"]),
            "final_eval_seeds_disjoint": not (used & final_seeds),
            "demonstration_success": demo_success, "wall_time_s": time.perf_counter() - t0,
            "curve": [[e, s, r] for e, s, r in points]}


def run_ppo_weights(seed: int, episodes: int, eval_episodes: int, n_demos: int) -> dict:
    import torch

    from promp_gym.evaluation import evaluate
    from promp_gym.rl import refine
    from promp_gym.rl.refine import PPO_ACTION_SCALE

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    policy, demo_success = imitation_policy(seed, n_demos)
    batch = 32
    result = refine(policy, ENV_ID, algorithm="ppo", episodes=episodes, n_envs=1, seed=seed, batch_size=batch,
                    eval_every=1, eval_episodes=eval_episodes, progress=False)
    points = [(c["episodes"], c["eval_success"], c["eval_return"]) for c in result.curve
              if c["eval_success"] is not None]
    final = evaluate(result.policy, n_episodes=100, seed=final_eval_seed(seed))
    return {"method": "ppo-weights", "seed": seed, "episodes_to_95": first_reaching(points),
            "final_success": final["success_rate"], "final_return": final["mean_return"],
            "episodes_used": int(result.provenance["episodes_used"]), "resolution_episodes": batch,
            "batch_size": batch, "eval_every": 1, "eval_episodes": eval_episodes,
            "action_scale": PPO_ACTION_SCALE, "unstable_rollouts": int(result.provenance["unstable_rollouts"]),
            "demonstration_success": demo_success,
            "wall_time_s": time.perf_counter() - t0, "curve": [[e, s, r] for e, s, r in points]}


def _scaled_env(a_max: float):
    import gymnasium as gym
    from gymnasium import spaces

    import promp_gym  # noqa: F401

    class ScaledAction(gym.ActionWrapper):
        """[-1, 1] -> +-a_max (the via-point env's own box is +-1e4)."""

        def __init__(self, env):
            super().__init__(env)
            self.action_space = spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)

        def action(self, action):
            return a_max * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)

    return ScaledAction(gym.make(ENV_ID))


def _evaluate_sb3(model, venv, envs, seed0: int):
    """Deterministic policy on ``len(envs)`` episodes seeded seed0 + k, stepped in lockstep."""
    n = len(envs)
    obs = np.stack([e.reset(seed=seed0 + k)[0] for k, e in enumerate(envs)])
    done, ret, succ = np.zeros(n, bool), np.zeros(n), np.zeros(n, bool)
    while not done.all():
        act, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
        for k in np.flatnonzero(~done):
            o, r, term, trunc, info = envs[k].step(act[k])
            obs[k], ret[k] = o, ret[k] + r
            if term or trunc:
                done[k], succ[k] = True, bool(info.get("is_success", False))
    return float(succ.mean()), float(ret.mean())


def run_sb3(algo: str, seed: int, steps: int, eval_every_steps: int, eval_episodes: int, a_max: float) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    horizon = gym.make(ENV_ID).unwrapped.horizon
    venv = VecNormalize(DummyVecEnv([lambda: _scaled_env(a_max)]), norm_obs=True, norm_reward=True, gamma=0.99)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=0)
    eval_envs = [_scaled_env(a_max) for _ in range(eval_episodes)]
    points = []

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every_steps == 0:
                s, r = _evaluate_sb3(self.model, venv, eval_envs, SB3_EVAL + DEMO_SEED_FACTOR * seed)
                points.append((self.num_timesteps / horizon, s, r))
            return True

    model.learn(total_timesteps=steps, callback=Evaluate())
    if not points or points[-1][0] != model.num_timesteps / horizon:
        s, r = _evaluate_sb3(model, venv, eval_envs, SB3_EVAL + DEMO_SEED_FACTOR * seed)
        points.append((model.num_timesteps / horizon, s, r))
    final_envs = [_scaled_env(a_max) for _ in range(100)]
    fs, fr = _evaluate_sb3(model, venv, final_envs, final_eval_seed(seed))
    wall = time.perf_counter() - t0
    e95 = first_reaching(points)
    return {"method": f"sb3-{algo}", "seed": seed, "episodes_to_95": e95, "final_success": fs,
            "final_return": fr, "episodes_used": model.num_timesteps / horizon, "steps_used": int(model.num_timesteps),
            "resolution_episodes": eval_every_steps / horizon, "eval_every_steps": eval_every_steps,
            "eval_episodes": eval_episodes, "a_max": a_max, "deterministic_eval": True,
            "wall_time_s": wall, "steps_per_second": model.num_timesteps / wall,
            "curve": [[e, s, r] for e, s, r in points]}


def run_job(job: dict) -> dict:
    """Run one (method, seed) job in a worker process."""
    import promp_gym  # noqa: F401  (registers the tasks in the worker)

    kind = job["kind"]
    if kind == "weight_space":
        return run_weight_space(job["method"], job["seed"], job["episodes"], job["eval_episodes"], job["n_demos"])
    if kind == "ppo_weights":
        return run_ppo_weights(job["seed"], job["episodes"], job["eval_episodes"], job["n_demos"])
    if kind == "sb3":
        return run_sb3(job["algo"], job["seed"], job["steps"], job["eval_every_steps"], job["eval_episodes"],
                       job["a_max"])
    if kind == "imitation":
        from promp_gym.evaluation import evaluate

        policy, demo_success = imitation_policy(job["seed"], job["n_demos"])
        row = evaluate(policy, n_episodes=100, seed=final_eval_seed(job["seed"]))
        return {"method": "imitation", "seed": job["seed"], "success": row["success_rate"],
                "mean_return": row["mean_return"], "demonstration_success": demo_success,
                "demo_seed": demo_seed(job["seed"])}
    raise ValueError(f"unknown job kind {kind!r}")


# ----------------------------------------------------------------------------- measurements
def action_bound(n: int = 200) -> tuple[float, float]:
    """(a_max, largest |u|) from ``n`` optimal (unbiased) demonstrations, demonstration seed 0."""
    import promp_gym

    demos = promp_gym.collect_demonstrations(ENV_ID, n=n, seed=0)
    largest = float(max(np.abs(a).max() for a in demos.actions()))
    return float(10 * math.ceil(largest / 10)), largest


def measure_speed(episodes: int, n_envs: int, n_demos: int, repeats: int) -> dict:
    """Wall-clock of ``episodes`` PoWER refinement episodes with n_envs=1 and n_envs=N, same seed."""
    from promp_gym.rl import refine
    from promp_gym.tasks import TASKS

    policy, _ = imitation_policy(1, n_demos)
    train = TASKS[ENV_ID]["train"]
    kw = dict(algorithm="power", episodes=episodes, seed=1, batch_size=train["batch_size"]["power"],
              optimizer_kwargs=train["optimizer_kwargs"]["power"], eval_every=10 ** 9, eval_episodes=1,
              progress=False)
    out, runs = {}, {}
    for n in sorted({1, int(n_envs)}):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            runs[n] = refine(policy, ENV_ID, n_envs=n, **kw)
            times.append(time.perf_counter() - t0)
        out[f"n_envs_{n}"] = {"n_envs": n, "wall_s": times, "best_wall_s": min(times),
                              "seconds_per_1000_episodes": 1000 * min(times) / runs[n].provenance["episodes_used"]}
    ref = runs[1]
    numbers = lambda r: [(c["episodes"], c["batch_return"], c["eval_success"], c["eval_return"]) for c in r.curve]
    identical = all(numbers(r) == numbers(ref) and np.array_equal(r.policy.promp.weight_mean,
                                                                  ref.policy.promp.weight_mean)
                    for r in runs.values())
    one, many = out["n_envs_1"], out[f"n_envs_{int(n_envs)}"]
    return {"algorithm": "power", "episodes": episodes, "seed": 1, "repeats": repeats,
            "evaluation": "none during the run (eval_every=1e9; the final iteration's 1-episode evaluation is "
                          "included)", **out,
            "speedup": one["best_wall_s"] / many["best_wall_s"], "identical_numbers": bool(identical),
            "cpu_count": os.cpu_count()}


# ----------------------------------------------------------------------------- summary
def _median_episodes(values):
    vals = [math.inf if v is None else float(v) for v in values]
    m = float(np.median(vals)) if vals else math.inf
    return None if math.isinf(m) else m


def summarise(results: dict, budget: int) -> dict:
    methods = {}
    for name in METHODS:
        rows = sorted((r for r in results.values() if r.get("method") == name), key=lambda r: r["seed"])
        if not rows:
            continue
        methods[name] = {
            "label": LABELS[name], "seeds": [r["seed"] for r in rows],
            "uses_demonstrations": name not in FROM_SCRATCH,
            "median": {"episodes_to_95": _median_episodes([r["episodes_to_95"] for r in rows]),
                       "final_success": float(np.median([r["final_success"] for r in rows])),
                       "final_return": float(np.median([r["final_return"] for r in rows]))},
            "resolution_episodes": max(r["resolution_episodes"] for r in rows),
            "per_seed": {str(r["seed"]): r for r in rows},
        }
    imit = sorted((r for r in results.values() if r.get("method") == "imitation"), key=lambda r: r["seed"])
    imitation = None
    if imit:
        succ = [r["success"] for r in imit]
        imitation = {"per_seed": {str(r["seed"]): r for r in imit}, "median_success": float(np.median(succ)),
                     "max_success": float(max(succ)), "at_most_60_percent": bool(max(succ) <= 0.60)}
    checks = {}
    for key, scratch in (("demonstration_free", FROM_SCRATCH),
                         ("with_start_random_as_scratch", FROM_SCRATCH + RANDOM_START)):
        present = [m for m in scratch if m in methods]
        reached = {m: methods[m]["median"]["episodes_to_95"] for m in present
                   if methods[m]["median"]["episodes_to_95"] is not None}
        best = min(reached, key=reached.get) if reached else None
        per = {}
        for m in IMITATION_INIT:
            if m not in methods:
                continue
            e = methods[m]["median"]["episodes_to_95"]
            if e is None:
                per[m] = {"episodes_to_95": None, "ratio": None, "holds": False,
                          "statement": "imitation-initialised run did not reach 95% (median)"}
            elif best is not None:
                ratio = reached[best] / e
                per[m] = {"episodes_to_95": e, "ratio": ratio, "lower_bound": False, "holds": ratio >= 10,
                          "statement": f"{reached[best]:g} / {e:g} = {ratio:.1f}x"}
            else:
                ratio = budget / e
                per[m] = {"episodes_to_95": e, "ratio": ratio, "lower_bound": True, "holds": ratio >= 10,
                          "statement": f"> {budget} / {e:g} = {ratio:.1f}x (no from-scratch method reached 95% "
                                       f"within {budget} episodes)"}
        checks[key] = {"from_scratch_methods": present, "best_from_scratch": best,
                       "best_from_scratch_episodes_to_95": reached.get(best) if best else None,
                       "per_method": per, "all_hold": bool(per) and all(v["holds"] for v in per.values())}
    return {"methods": methods, "imitation": imitation, "check_10x": checks}


def _fmt_ep(v):
    return "-" if v is None else f"{v:g}"


def format_table(out: dict) -> str:
    s = out["summary"]
    lines = [f"{'method':<24}{'seeds':>6}{'ep. to 95%':>13}{'res.':>6}  {'per seed':<26}{'final succ.':>12}  "
             f"{'per seed':<26}{'final return':>13}"]
    for name, m in s["methods"].items():
        per = m["per_seed"]
        e95 = " ".join(_fmt_ep(r["episodes_to_95"]) for r in per.values())
        fs = " ".join(f"{r['final_success']:.2f}" for r in per.values())
        med = m["median"]
        med_e95 = "not reached" if med["episodes_to_95"] is None else f"{med['episodes_to_95']:g}"
        lines.append(f"{m['label']:<24}{len(per):>6}{med_e95:>13}{m['resolution_episodes']:>6g}  {e95:<26}"
                     f"{med['final_success']:>12.2f}  {fs:<26}{med['final_return']:>13.4g}")
    if s["imitation"]:
        im = s["imitation"]
        im_succ = " ".join(f"{r['success']:.2f}" for r in im["per_seed"].values())
        lines.append(f"{'imitation policy':<24}{len(im['per_seed']):>6}{'':>13}{'':>6}  {'':<26}"
                     f"{im['median_success']:>12.2f}  {im_succ:<26}"
                     f"{np.median([r['mean_return'] for r in im['per_seed'].values()]):>13.4g}")
        lines.append(f"imitation success <= 60% on every seed: {'yes' if im['at_most_60_percent'] else 'NO'} "
                     f"(max {100 * im['max_success']:.0f}%)")
    lines.append("episodes to 95%: '-' = not reached within the budget; median over seeds counts 'not reached' "
                 "as larger than the budget")
    for key, c in s["check_10x"].items():
        lines.append(f"10x check [{key}] best from scratch: {c['best_from_scratch'] or 'none reached 95%'}"
                     + (f" ({c['best_from_scratch_episodes_to_95']:g} episodes)" if c["best_from_scratch"] else ""))
        for m, v in c["per_method"].items():
            lines.append(f"    {LABELS[m]:<24} {v['statement']:<70} {'holds' if v['holds'] else 'FAILS'}")
    sp = out.get("speed")
    if sp:
        n = [k for k in sp if k.startswith("n_envs_")]
        lines.append("wall-clock per 1000 refinement episodes (PoWER, seed 1): " + ", ".join(
            f"n_envs={sp[k]['n_envs']}: {sp[k]['seconds_per_1000_episodes']:.2f} s" for k in n)
                     + f"; speed-up {sp['speedup']:.2f}x; identical numbers: {sp['identical_numbers']}")
    return "\n".join(lines)


def write_json(path: str, out: dict) -> None:
    from promp_gym.files import atomic_write_json

    atomic_write_json(path, out, indent=1)


# ----------------------------------------------------------------------------- main
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, help="output file (rewritten after every finished job)")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default 1 2 3 4 5; quick: 1)")
    ap.add_argument("--episodes", type=int, default=None, help="training budget in episodes (1000; quick: 100)")
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    ap.add_argument("--n-envs", type=int, default=2,
                    help="worker processes (CPU cores) for the jobs, and the n_envs compared with 1 (2)")
    ap.add_argument("--sac-seeds", type=int, nargs="+", default=None,
                    help="seeds of SB3 SAC (default 1 2: ~27 min per run here; quick: the seeds)")
    ap.add_argument("--eval-episodes", type=int, default=100, help="episodes of each in-training evaluation")
    ap.add_argument("--quick", action="store_true", help="1 seed, 100 episodes, tiny step-based budgets (< 60 s)")
    args = ap.parse_args(argv)
    seeds = args.seeds or ([1] if args.quick else [1, 2, 3, 4, 5])
    episodes = args.episodes or (100 if args.quick else 1000)
    sac_seeds = args.sac_seeds or (seeds if args.quick else [s for s in (1, 2) if s in seeds] or seeds[:1])
    if episodes < 1 or args.n_envs < 1 or args.eval_episodes < 1:
        ap.error("--episodes, --n-envs and --eval-episodes must be >= 1")
    if 0 in seeds:
        print("warning: seed 0 was the pilot on which the settings were chosen", file=sys.stderr)
    n_demos = 200
    import gymnasium as gym

    import promp_gym  # noqa: F401

    horizon = gym.make(ENV_ID).unwrapped.horizon
    if args.quick:
        steps = {"ppo": 1000, "sac": 300}
        eval_every_steps = {"ppo": 500, "sac": 150}
    else:
        steps = {"ppo": episodes * horizon, "sac": episodes * horizon}
        eval_every_steps = {"ppo": 5000, "sac": 5000}
    start = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - start:7.1f} s] {msg}", flush=True)

    a_max, largest = action_bound()
    folder = os.path.dirname(os.path.abspath(args.json))
    os.makedirs(folder, exist_ok=True)
    from promp_gym.tasks import TASKS

    out = {"complete": False, "settings": {
        "env_id": ENV_ID, "seeds": seeds, "pilot_seed": 0,
        "pilot_note": "the per-algorithm settings in TASKS[env]['train'] were chosen on demonstration seed 0; "
                      "the benchmark uses seeds 1-5",
        "episodes": episodes, "quick": bool(args.quick), "target_success": TARGET,
        "eval_episodes": args.eval_episodes, "final_eval_episodes": 100, "n_demos": n_demos,
        "demonstrator_kwargs": TASKS[ENV_ID]["train"]["demonstrator_kwargs"],
        "fit": TASKS[ENV_ID]["fit"], "controller": TASKS[ENV_ID]["controller"],
        "train_settings": TASKS[ENV_ID]["train"], "resolution_target_episodes": RESOLUTION,
        "prior_std": PRIOR_STD,
        "seed_streams": {"demonstrations": "1000*seed + i, i < 200",
                         "final_evaluation": f"{FINAL_EVAL} + 1000*seed + k, k < 100 (all methods)",
                         "weight_space_in_training_evaluation": "refine's EVAL_STREAM of the run seed",
                         "step_based_in_training_evaluation": f"{SB3_EVAL} + 1000*seed + k",
                         "step_based_training": "SB3 model seed = seed"},
        "step_based": {"budget_steps": steps, "eval_every_steps": eval_every_steps, "horizon": horizon,
                       "a_max": a_max, "largest_optimal_action": largest,
                       "a_max_rule": "largest |u| of 200 optimal (bias 0) demonstrations, demonstration seed 0, "
                                     "rounded up to the next 10",
                       "normalisation": "VecNormalize(norm_obs=True, norm_reward=True, gamma=0.99)",
                       "hyperparameters": "SB3 defaults (MlpPolicy)", "sac_seeds": sac_seeds,
                       "evaluation": "deterministic policy"},
        "from_scratch_methods": list(FROM_SCRATCH), "random_start_methods": list(RANDOM_START),
        "random_start_note": "start='random' starts at mu_w + L a, a ~ N(0, I): a draw from the demonstration "
                             "distribution, executed with the demonstrations' covariance, so it uses the "
                             "demonstrations; the *-prior rows use none",
        "n_workers": args.n_envs, "threads_per_worker": 1,
        "python": sys.version.split()[0], "numpy": np.__version__, "platform": platform.platform(),
        "cpu_count": os.cpu_count()}, "results": {}}
    try:
        import cma
        import stable_baselines3
        import torch

        out["settings"].update({"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                                "gymnasium": gym.__version__, "cma": cma.__version__})
    except ImportError:
        pass
    write_json(args.json, out)
    log(f"a_max = {a_max:g} (largest optimal |u| = {largest:.1f}); measuring refinement speed")
    out["speed"] = measure_speed(200 if args.quick else 1000, args.n_envs, n_demos, 1 if args.quick else 2)
    log("speed: " + ", ".join(f"n_envs={v['n_envs']} {v['seconds_per_1000_episodes']:.2f} s/1000 ep"
                              for k, v in out["speed"].items() if k.startswith("n_envs_"))
        + f", identical numbers: {out['speed']['identical_numbers']}")
    write_json(args.json, out)

    jobs = []
    for m in args.methods:
        if m == "sb3-sac":
            jobs += [{"kind": "sb3", "method": m, "algo": "sac", "seed": s, "steps": steps["sac"],
                      "eval_every_steps": eval_every_steps["sac"], "eval_episodes": args.eval_episodes,
                      "a_max": a_max} for s in sac_seeds]
        elif m == "sb3-ppo":
            jobs += [{"kind": "sb3", "method": m, "algo": "ppo", "seed": s, "steps": steps["ppo"],
                      "eval_every_steps": eval_every_steps["ppo"], "eval_episodes": args.eval_episodes,
                      "a_max": a_max} for s in seeds]
        elif m == "ppo-weights":
            jobs += [{"kind": "ppo_weights", "method": m, "seed": s, "episodes": episodes,
                      "eval_episodes": args.eval_episodes, "n_demos": n_demos} for s in seeds]
        else:
            jobs += [{"kind": "weight_space", "method": m, "seed": s, "episodes": episodes,
                      "eval_episodes": args.eval_episodes, "n_demos": n_demos} for s in seeds]
    jobs += [{"kind": "imitation", "method": "imitation", "seed": s, "n_demos": n_demos} for s in seeds]
    order = {"sb3": 0, "ppo_weights": 1, "weight_space": 2, "imitation": 3}
    jobs.sort(key=lambda j: (order[j["kind"]], j.get("algo") != "sac"))

    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=args.n_envs, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_job, j): j for j in jobs}
        for fut in as_completed(futures):
            j = futures[fut]
            r = fut.result()
            out["results"][f"{j['method']}/{j['seed']}"] = r
            out["summary"] = summarise(out["results"], episodes)
            write_json(args.json, out)
            if j["kind"] == "imitation":
                log(f"imitation seed {j['seed']}: success {r['success']:.2f}")
            else:
                log(f"{j['method']} seed {j['seed']}: episodes to 95% {_fmt_ep(r['episodes_to_95'])}, "
                    f"final success {r['final_success']:.2f}, return {r['final_return']:.4g} "
                    f"({r['wall_time_s']:.0f} s)")
    out["summary"] = summarise(out["results"], episodes)
    out["settings"]["wall_time_s"] = time.perf_counter() - start
    out["complete"] = True
    write_json(args.json, out)
    print(format_table(out))
    print(f"wall time {out['settings']['wall_time_s']:.1f} s; wrote {args.json}")
    return out


if __name__ == "__main__":
    main()
