#!/usr/bin/env python
"""Why the hockey reproductions miss the demonstrations' costs (issue 5, acceptance 1): the measurements.

For each demonstration set of promp_gym/Hockey-v0 (seed ``--seed``; the ProMP of
:mod:`promp_gym.experiments.hockey`, ``N_BASIS`` Gaussian bases) it measures, each with ``--n``
executions scored against the combination goal (straight, 1.5 m) like ``scripts/bench_hockey.py``:

``demos``            the demonstrations' resting angles / distances and the set's Table 2.4 cost;
``promp_tracked``    (a) the ProMP's own samples, executed through a tracking path (the sample's
                     acceleration plus a PD on it, kp 100, kd 20: the demonstrator's feedback), no
                     stochastic controller -- what the fitted distribution itself shoots;
``controller``       the model-based stochastic feedback controller as the benchmark runs it;
``controller_deterministic``  the same without the injected control noise (Eq. 2.28's eps_u);
``controller_promp_start``    the controller, but each execution's arm state set at t = 0 to a
                     sample of the ProMP's own start distribution instead of the env's reset noise;
``model_analytic``   the controller's closed-loop covariance on its own plant model from the
                     ProMP's start, propagated without sampling
                     (:meth:`ModelBasedController.closed_loop_covariance`): executed / ProMP
                     joint standard deviation (smallest, largest) at ``--analytic-steps``, and the
                     largest gain;
``model_plant``      (b) the controller on its own plant model (``HockeyEnv.dynamics_model``, no
                     MuJoCo), ``--model-rollouts`` rollouts started from the ProMP's start
                     distribution and from the env's reset distribution: executed / ProMP standard
                     deviation of every joint at ``--t-check``, and the executed / ProMP variance
                     along the ProMP's covariance eigenvectors (smallest first) there.

Each controller row also reports the executed / ProMP standard deviation of the joint angles
at ``--t-check`` (default step 500, before the impact at about 0.55 s), the mean number of steps
with clipped torques, and the cost ratio to the demonstrations.  The measured numbers and the
conclusions are in ``scripts/bench_hockey.py``'s docstring.

Usage::

    OMP_NUM_THREADS=1 python scripts/diagnose_hockey_repro.py --json OUT [--seed 1] [--n 20]
        [--model-rollouts 300] [--t-check 500] [--regularization 1e-5 1e-3]
        [--covariance-target regularized] [--closed-loop-iterations 3] [--analytic-steps 300 500 550 700]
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
from promp_gym.control.model_based import COVARIANCE_TARGETS, ModelBasedController  # noqa: E402
from promp_gym.core.promp import ProMP  # noqa: E402
from promp_gym.demonstrations import collect_demonstration_sets  # noqa: E402
from promp_gym.experiments.hockey import ANGLE_SET_DISTANCE, ENV_ID, N_BASIS, REGULARIZATION, costs  # noqa: E402
from promp_gym.tasks.hockey.env import HockeyEnv  # noqa: E402

N = HockeyEnv.n_dof
KEYS = {"distance": "distance_cost", "angle": "angle_cost"}
TRACK_KP, TRACK_KD = 100.0, 20.0


def outcome(infos, key, demo_cost=None):
    a = np.array([f["rest_angle"] for f in infos])
    d = np.array([f["rest_distance"] for f in infos])
    c = float(np.mean(costs(a, d)[key]))
    row = {"angle_mean": float(a.mean()), "angle_std": float(a.std()), "distance_mean": float(d.mean()),
           "distance_std": float(d.std()), key: c,
           "torque_clipped_steps_mean": float(np.mean([f["n_torque_clipped"] for f in infos]))}
    if demo_cost is not None:
        row["cost_ratio"] = c / demo_cost
    return row


def run_tracked(env, traj, i):
    """Execute one sampled trajectory (T+1, 2N) through the acceleration + PD tracking path."""
    obs, _ = env.reset(seed=10000 + i, options={"goal": (0.0, ANGLE_SET_DISTANCE)})
    qd = traj[:, N:]
    info = {}
    for t in range(env.horizon):
        y = env.state_from_observation(obs)
        acc = (qd[t + 1] - qd[t]) / env.dt
        obs, _, _, _, info = env.step(acc + TRACK_KP * (traj[t, :N] - y[:N]) + TRACK_KD * (traj[t, N:] - y[N:]))
    return info


def run_controller(env, ctrl, n, rng, deterministic=False, promp_start=None):
    infos, states = [], []
    for i in range(n):
        obs, _ = env.reset(seed=10000 + i, options={"goal": (0.0, ANGLE_SET_DISTANCE)})
        if promp_start is not None:
            y0 = rng.multivariate_normal(*promp_start)
            qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
            qpos[:N], qvel[:N] = y0[:N], y0[N:]
            env.set_state(qpos, qvel)
            env.inverse_dynamics.reset(env.data)
            obs = env._get_obs()
        ys, info = [], {}
        for t in range(env.horizon):
            y = env.state_from_observation(obs)
            ys.append(y)
            obs, _, _, _, info = env.step(ctrl.act(y, t, rng, deterministic=deterministic))
        infos.append(info)
        states.append(ys)
    return infos, np.array(states)


def model_plant(env, ctrl, mean, cov, n, rng, start, t_check):
    ad, bd, _ = env.dynamics_model().discrete()
    if start == "promp":
        y = rng.multivariate_normal(mean[0], cov[0], n)
    else:
        y = np.tile(np.r_[env.init_qpos[:N], np.zeros(N)], (n, 1))
        y[:, :N] += rng.uniform(-env.reset_noise_scale, env.reset_noise_scale, (n, N))
    for t in range(t_check):
        y = y @ ad.T + ctrl.act(y, np.full(n, t), rng) @ bd.T
    sd = np.sqrt(np.diagonal(cov[t_check]))
    vals, vecs = np.linalg.eigh(cov[t_check])
    along = ((y - y.mean(0)) @ vecs).var(0) / vals
    return {"q_std_ratio": (y.std(0)[:N] / sd[:N]).round(3).tolist(),
            "qd_std_ratio": (y.std(0)[N:] / sd[N:]).round(3).tolist(),
            "eigen_variance_ratio_smallest_first": along.round(2).tolist()}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT", help="write the measurements to this JSON file")
    ap.add_argument("--seed", type=int, default=1, help="demonstration seed (default 1, the pilot seed)")
    ap.add_argument("--n", type=int, default=20, help="executions per row (default 20)")
    ap.add_argument("--model-rollouts", type=int, default=300, help="rollouts on the plant model (default 300)")
    ap.add_argument("--t-check", type=int, default=500, help="step at which the spreads are compared (default 500)")
    ap.add_argument("--regularization", type=float, nargs=2, default=REGULARIZATION, metavar=("POS", "VEL"),
                    help="the controller's state regularisation (default the benchmark's)")
    ap.add_argument("--covariance-target", choices=COVARIANCE_TARGETS, default="regularized",
                    help="what the controller's gains match (default regularized, the earlier execution's)")
    ap.add_argument("--closed-loop-iterations", type=int, default=3,
                    help="fixed-point iterations of --covariance-target closed_loop (default 3)")
    ap.add_argument("--analytic-steps", type=int, nargs="+", default=[300, 500, 550, 700],
                    help="steps of the analytic closed-loop spread row (default 300 500 550 700)")
    args = ap.parse_args(argv)
    for name in ("n", "model_rollouts"):
        if getattr(args, name) < 2:
            ap.error(f"--{name.replace('_', '-')} must be an integer >= 2, got {getattr(args, name)}")
    env = HockeyEnv()
    if not 1 <= args.t_check < env.horizon:
        ap.error(f"--t-check must be a step in [1, {env.horizon - 1}], got {args.t_check}")
    if min(args.regularization) <= 0:
        ap.error(f"--regularization must be two positive variances, got {args.regularization}")
    if args.closed_loop_iterations < 1:
        ap.error(f"--closed-loop-iterations must be >= 1, got {args.closed_loop_iterations}")
    if not all(1 <= t <= env.horizon for t in args.analytic_steps):
        ap.error(f"--analytic-steps must be steps in [1, {env.horizon}], got {args.analytic_steps}")
    t_start = time.perf_counter()
    sets = collect_demonstration_sets(ENV_ID, seed=args.seed)
    z = np.linspace(0.0, 1.0, env.horizon + 1)
    out = {"settings": {"seed": args.seed, "n": args.n, "model_rollouts": args.model_rollouts,
                        "t_check": args.t_check, "regularization": list(args.regularization), "n_basis": N_BASIS,
                        "covariance_target": args.covariance_target,
                        "closed_loop_iterations": args.closed_loop_iterations,
                        "tracking_gains": [TRACK_KP, TRACK_KD]}, "sets": {}}
    for name, key in KEYS.items():
        ds = sets[name]
        demo = outcome([ep["infos"] for ep in ds.episodes], key)
        dc = demo[key]
        promp = ProMP.fit(ds.positions(), n_basis=N_BASIS, dt=ds.dt)
        mean, cov = promp.state_distribution(z, 1.0, env.dt, "backward")
        cov = cov + 1e-14 * np.eye(2 * N)
        sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
        psi = promp.basis_matrix(z, 1.0, env.dt, "backward")
        rows = {"demos": demo}
        w = promp.sample_weights(args.n, np.random.default_rng(args.seed + 100))
        rows["promp_tracked"] = outcome([run_tracked(env, psi @ wi, i) for i, wi in enumerate(w)], key, dc)
        ctrl = ModelBasedController(promp, env.dynamics_model(), horizon=env.horizon,
                                    regularization=tuple(args.regularization),
                                    covariance_target=args.covariance_target,
                                    closed_loop_iterations=args.closed_loop_iterations)
        # the loop's covariance on its own model from the ProMP's start (no sampling): executed /
        # ProMP standard deviation of the joint angles, smallest and largest over the joints
        loop = np.sqrt(np.einsum("tii->ti", ctrl.closed_loop_covariance())[:, :N]) / sd[:, :N]
        rows["model_analytic"] = {"q_std_ratio_min_max": {str(t): [round(float(loop[t].min()), 3),
                                                                   round(float(loop[t].max()), 3)]
                                                          for t in args.analytic_steps},
                                  "largest_gain": float(np.abs(ctrl.gains["K"]).max())}
        for label, kw in (("controller", {}), ("controller_deterministic", {"deterministic": True}),
                          ("controller_promp_start", {"promp_start": (mean[0], cov[0])})):
            infos, states = run_controller(env, ctrl, args.n, np.random.default_rng(args.seed), **kw)
            rows[label] = outcome(infos, key, dc)
            rows[label]["q_std_ratio"] = (states[:, args.t_check, :N].std(0) / sd[args.t_check, :N]).round(3).tolist()
        rows["model_plant"] = {start: model_plant(env, ctrl, mean, cov, args.model_rollouts,
                                                  np.random.default_rng(args.seed), start, args.t_check)
                               for start in ("promp", "env_reset")}
        noise_std = np.sqrt(np.diagonal(ctrl.gains["noise"], axis1=1, axis2=2) / env.dt)
        rows["injected_noise_std_rad_s2"] = {"median": float(np.median(noise_std)), "max": float(noise_std.max())}
        out["sets"][name] = rows
        print(name, json.dumps({k: {kk: vv for kk, vv in v.items() if not isinstance(vv, list)}
                                for k, v in rows.items() if k != "model_plant"}, indent=1), flush=True)
    env.close()
    out["seconds"] = time.perf_counter() - t_start
    atomic_write_json(args.json, out, indent=2)
    return out


if __name__ == "__main__":
    main()
