#!/usr/bin/env python
"""Why the quad-link reproductions are narrower in joint space than the demonstrations.

``scripts/bench_box_pushing.py`` measures the shipped quad-link policy's joint-position spread
at 53-73 % of the demonstrated one (``joint_spread_ratio``), while Fig. 3.6 of the thesis shows
the two matching.  This script measures where the spread goes.  It runs the shipped ProMP
(``policies/QuadLinkViaPoint-v1.npz``, fitted to the task's ``default`` demonstration set of
seed 0) through :class:`~promp_gym.control.model_free.ModelFreeController`, ``--episodes``
episodes per row (reset seeds ``--seed + i``, controller seed ``--seed``), with:

``alpha_A``          the correction's switch ``alpha`` of Eq. 3.25 set to ``A`` (``beta`` = 1, the
                     relative likelihood of the module docstring: the correction takes over at
                     the Mahalanobis distance ``sqrt(2 A)`` of ``[q, qdot]`` from the
                     demonstrated distribution); 8 is the task's default (distance 4);
``no_correction``    the correction switched off (the learned feedback of Eq. 3.18-3.22 alone);
``no_correction_deterministic``  the same without the sampled action noise ``Sigma_u``;
``no_correction_residual_noise``  the same with the demonstrations' action residual ``Sigma_y``
                     of the control channels (the white part of the demonstrator's torque noise,
                     which the smooth control basis does not represent) added to ``Sigma_u``;
``demonstrator``     ``--episodes`` fresh episodes of the demonstrator with the set's settings
                     (reset seeds 50000 + i): what a perfect reproduction scores against the 30
                     demonstrations.

Each row reports the success rate (both via-points within the env's 0.05-m tolerance), the
fraction of steps on which the correction dominates, the mean via-point distances, the
reproductions' joint-position spread over the demonstrations' (per joint, mean over
t >= 0.2 s, as ``bench_box_pushing.joint_spread_ratio``), the offset of their mean joint
positions from the demonstrations' in demonstrated standard deviations (per joint, the largest
over t >= 0.2 s and the value at each via-point), and the end-effector's spread at the
two via-points (the root of the trace of the x-z covariance, mm; the demonstrations': 9.4 and 11.1 mm).

Usage::

    python scripts/diagnose_quad_link_spread.py --json OUT [--episodes 200] [--seed 1000]

Measured (200 episodes, seed 1000; 23 s): see the README's quad-link paragraph.  In short, the
contraction is the correction's doing, not the learned feedback's: without the correction the
spread is 0.86-1.16 of the demonstrated, with it 0.55-0.71; the correction dominates only 2.8 %
of the steps but pulls exactly the outer rollouts to the mean.  Raising ``alpha`` trades
success for spread (distance 7: correction 1.0 %, the thesis's "around 1 %", spread 0.82-1.08,
success 81.5 %): the learned controller reproduces the joint marginals but not the tight
null-space correlation that holds the end-effector on the second via-point.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gymnasium as gym  # noqa: E402

from promp_gym.files import atomic_write_json  # noqa: E402
from promp_gym.demonstrations import collect_demonstration_sets, collect_demonstrations  # noqa: E402
from promp_gym.plotting import rollout_observations  # noqa: E402
from promp_gym.policy import ProMPPolicy  # noqa: E402
from promp_gym.robots.planar_arm import forward_kinematics  # noqa: E402
from promp_gym.tasks import TASKS  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
ENV_ID = "promp_gym/QuadLinkViaPoint-v1"
POLICY = os.path.join(ROOT, "policies", "QuadLinkViaPoint-v1.npz")
ALPHAS = (8.0, 12.5, 18.0, 24.5, 32.0, 50.0)
N_DOF = 4
FROM_TIME = 0.2
FRESH_DEMO_SEED = 50_000        # reset seeds of the demonstrator's fresh episodes (no demonstration set uses them)


def run_policy(policy, episodes, seed, deterministic=False):
    """Joint positions ``(episodes, T + 1, 4)`` and final infos of ``episodes`` episodes."""
    policy.reset_statistics()
    infos: list = []
    obs = rollout_observations(policy, ENV_ID, episodes, seed, deterministic=deterministic, infos=infos)
    return obs[..., :N_DOF], infos


def ee_spread_at(q_paths, steps):
    """Root of the trace of the end-effector's x-z covariance at each of ``steps`` (m)."""
    ee = forward_kinematics(q_paths[:, steps])[..., :2]             # (episodes, steps, 2)
    return [float(np.sqrt(np.trace(np.cov(ee[:, j].T)))) for j in range(len(steps))]


def row(q_paths, infos, demo_q, via_steps, dt, correction_fraction=None):
    k = int(round(FROM_TIME / dt))
    demo_std = demo_q.std(axis=0, ddof=1)
    ratio = (q_paths.std(axis=0, ddof=1)[k:] / demo_std[k:]).mean(axis=0)
    offset = np.abs(q_paths.mean(axis=0) - demo_q.mean(axis=0)) / demo_std       # (T + 1, 4)
    dist = np.array([i["via_distances"] for i in infos], dtype=float)
    out = {"success_rate": float(np.mean([bool(i.get("is_success", False)) for i in infos])),
           "via_distance_mm_mean": (1000 * np.nanmean(dist, axis=0)).tolist(),
           "joint_spread_ratio": ratio.tolist(),
           "mean_offset_sigma_max": offset[k:].max(axis=0).tolist(),
           "mean_offset_sigma_at_via_points": offset[via_steps].tolist(),
           "ee_spread_mm_at_via_points": [1000 * v for v in ee_spread_at(q_paths, via_steps)]}
    if correction_fraction is not None:
        out["correction_fraction"] = float(correction_fraction)
    return out


def with_residual_action_noise(policy):
    """Add the fitted ProMP's control-channel residual ``Sigma_y`` to the controller's ``Sigma_u``.

    A diagnosis only (no controller option does this): the controller's noise tables are
    replaced in place by ``Sigma_u + diag(Sigma_y,u)`` and their square roots.
    """
    tables = policy.controller.tables
    extra = np.diag(policy.promp.observation_noise[-policy.promp.n_control:])
    noise = tables["noise"] + extra
    vals, vecs = np.linalg.eigh(noise)
    tables["noise"] = noise
    tables["noise_root"] = vecs * np.sqrt(np.maximum(vals, 0.0))[..., None, :]
    return float(np.mean(np.diagonal(extra))), float(np.mean(np.einsum("tii->t", tables["noise"] - extra)) / extra.shape[0])


def measure(episodes: int, seed: int) -> dict:
    shipped = ProMPPolicy.load(POLICY)
    demo_seed = int(shipped.metadata["training"]["demo_seed"])
    demos = collect_demonstration_sets(ENV_ID, ["default"], seed=demo_seed)["default"]
    demo_q = np.array(demos.positions())[..., :N_DOF]
    env = gym.make(ENV_ID)
    base = env.unwrapped
    via_steps = [int(s) for s in base.via_steps]
    env.close()
    dt = demos.dt
    kwargs = dict(shipped.controller_kwargs)
    rows = {}

    def controller(**over):
        return ProMPPolicy(shipped.promp, ENV_ID, controller="model_free", **{**kwargs, **over})

    for a in ALPHAS:
        pol = controller(alpha=a)
        q, infos = run_policy(pol, episodes, seed)
        rows[f"alpha_{a:g}"] = {"alpha": a, "switch_mahalanobis": float(np.sqrt(2 * a)),
                                **row(q, infos, demo_q, via_steps, dt, pol.correction_fraction)}
    for label, det in (("no_correction", False), ("no_correction_deterministic", True)):
        q, infos = run_policy(controller(correction=False), episodes, seed, deterministic=det)
        rows[label] = row(q, infos, demo_q, via_steps, dt)
    pol = controller(correction=False)
    added, kept = with_residual_action_noise(pol)
    q, infos = run_policy(pol, episodes, seed)
    rows["no_correction_residual_noise"] = {"added_variance_mean_Nm2": added, "sigma_u_variance_mean_Nm2": kept,
                                            **row(q, infos, demo_q, via_steps, dt)}
    dset = TASKS[ENV_ID]["demonstration_sets"]["default"]
    fresh = collect_demonstrations(ENV_ID, n=episodes, seed=FRESH_DEMO_SEED, env_kwargs=dset["env_kwargs"],
                                   demonstrator_kwargs=dset["demonstrator_kwargs"])
    fq = np.array(fresh.positions())[..., :N_DOF]
    rows["demonstrator"] = row(fq, [ep["infos"] for ep in fresh.episodes], demo_q, via_steps, dt)
    rows["demonstrations"] = {"ee_spread_mm_at_via_points": [1000 * v for v in ee_spread_at(demo_q, via_steps)],
                              "n": int(len(demo_q))}
    return {"env_id": ENV_ID, "policy": os.path.relpath(POLICY, ROOT), "episodes": episodes, "seed": seed,
            "demo_seed": demo_seed, "controller_kwargs_default": {k: v for k, v in kwargs.items() if k not in ("kp", "kd")},
            "from_time_s": FROM_TIME, "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="output file")
    ap.add_argument("--episodes", type=int, default=200, help="episodes per row (200)")
    ap.add_argument("--seed", type=int, default=1000, help="reset seeds seed + i and the controller seed (1000)")
    args = ap.parse_args(argv)
    if args.episodes < 2:
        ap.error(f"--episodes must be an integer >= 2, got {args.episodes}")
    t0 = time.perf_counter()
    out = measure(args.episodes, args.seed)
    out["wall_time_s"] = time.perf_counter() - t0
    print(f"{'row':<32}{'success':>8}{'corr.':>7}  joint spread / demonstrated   ee spread at via-points (mm)")
    for name, r in out["rows"].items():
        if "success_rate" not in r:
            print(f"{name:<32}{'':>8}{'':>7}  {'':<29}{np.round(r['ee_spread_mm_at_via_points'], 1)}")
            continue
        corr = f"{100 * r['correction_fraction']:.1f}%" if "correction_fraction" in r else "-"
        print(f"{name:<32}{100 * r['success_rate']:>7.1f}%{corr:>7}  {str(np.round(r['joint_spread_ratio'], 2)):<29}"
              f"{np.round(r['ee_spread_mm_at_via_points'], 1)}")
    atomic_write_json(args.json, out, indent=2)
    print(f"-> {args.json} ({out['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
