#!/usr/bin/env python
"""Box pushing and the quad-link via-points with model-free ProMPs (thesis Sec. 3.4.2-3.4.4; issue 4, acceptance 2-5).

``python scripts/bench_box_pushing.py --json scripts/results/bench_box_pushing.json`` fits every policy with
the settings of ``promp_gym.tasks.TASKS`` from the demonstration sets recorded with
``--demo-seed`` (default 0, the seed of the shipped policies; set ``k`` of a task uses seeds
``seed + 1000 k + i``), then measures:

``mixture`` (acceptance 2)
    The mixture of the three primitives of Sec. 3.4.2 (box at 2 m, box at 3 m, no box), the box
    position never observed: 100 episodes each with the box at 2 m, at 3 m, uniform in
    [2, 3] m (the env's default), and without a box.  Per condition: success rate
    (``info["is_success"]``: box within 0.05 m of its target and the fingertip within 0.05 m of
    the push path), the fraction of time the end-effector is inside the demonstrated 2-sigma
    band, the fraction of steps the correction controller dominated, and which primitive was
    selected at the end.

``single`` (acceptance 5)
    One model-free primitive fitted on all 60 demonstrations, same conditions and numbers.

``mixture_variants`` (diagnostics)
    The same mixture with one controller setting changed, the same episode seeds, boxes at 2 m, at
    3 m and uniform: ``offsets`` -- time offsets on (prior sigma_b = 0.1 s, 5 offsets per primitive;
    the shipped setting has none, see the pilot below); ``no_correction`` -- the correction
    controller off, which shows what adapts the push to a box between the demonstrated positions.

``heavy_box`` (acceptance 3)
    One primitive of the 20 heavy-box demonstrations (box at 2 m, 1000 kg, the demonstrator's
    pressing mode of ``TASKS``: a slow approach with ``gain=10``, then a push of about 15 N
    whose level and time course vary per demonstration).  Unconditioned, 100 episodes:
    fraction of (episode, step) pairs whose measured force ``F_x`` lies inside the
    demonstrated mean +- 2 sigma.  Conditioned on ``F_x = -5 N`` at t = 0.6 s and ``-15 N`` at
    t = 0.8 s (Eq. 3.15-3.17 on the sensor channel, accuracy ``Sigma* = (0.1 N)^2``), 20
    episodes: mean (and median) measured ``F_x`` at those times.

``quad_link`` (acceptance 4)
    The model-free controller of ``QuadLinkViaPoint-v1``, 100 episodes: both via-points within
    the env's tolerance (0.05 m) and the correction fraction; with the correction switched off
    as well; the fraction of 2000 samples of the fitted ProMP itself that meet both via-points
    (what a controller that reproduces the distribution exactly would score); the reproductions'
    joint-position spread over the demonstrations' and over the ProMP's (``joint_spread_ratio``,
    per joint, mean over t >= 0.2 s; a diagnosis, no target), also with the controller's action
    noise switched off (``joint_spread_ratio_deterministic``); and the same for the ``wide`` set
    (the demonstrator's default posture spread of 0.3 rad).  Why the spread is short of the
    demonstrated one (the correction, not the learned feedback) is measured by
    ``scripts/diagnose_quad_link_spread.py``.

Definitions the issue leaves open, stated:

* **The demonstrated 2-sigma band** of the end-effector is, per time step and per coordinate
  (x and z of ``forward_kinematics(q)``, for demonstrations and rollouts alike), the mean
  +- 2 standard deviations of the demonstrations of the same condition (box at 2 m: the box_2m
  set, ...); for the uniform box, which has no demonstrations of its own, the pooled 60
  demonstrations.  "Within the band x% of the time" counts (episode, step, coordinate)
  triples; the fraction of steps with *both* coordinates inside is reported beside it.  A
  perfect reproduction scores about 95% on the first and 91% on the second (two nearly
  independent 2-sigma tests), and the band comes from only 20 demonstrations, so the
  demonstrator's own fresh episodes are scored against the same band as the ceiling
  (``demonstrator_in_band``).
* **The force profile band** is the same on ``F_x`` of the heavy-box demonstrations, over the
  whole episode (also reported from t = 0.6 s on, when the fingertip pushes).
* **The heavy-box demonstrations.**  Force conditioning moves the controls only along
  directions in which the demonstrated forces and torques vary together.  The first heavy-box
  set (``heavy_box_tracking``, kept as a diagnostic row: the compliant pusher ``gain=2`` that
  just tracks the push reference) pushed with -14.5 +- 1.8 N at 0.6 s, correlated with the
  torques by only 0.09-0.27, and, as its reference runs on while the box stands still, folded
  the arm into the table from about 0.73 s (one-step force spikes down to -190 N): its
  conditioned forces missed by 5 and 3.5 N.  The demonstrator's pressing mode
  (``push_force``) is what a teacher does with an immovable box: approach it slowly, then
  press with a force that varies per demonstration and over time (forces and torques then
  correlate by -0.94 to -0.98).  It was designed on demonstration sets 1-5 (pilot, not
  seed 0).  A first version approached at the push reference's speed: its impact (a one-step
  spike of about -50 +- 55 N at 0.55 s) was spread by the smooth sensor basis into the fitted
  mean at 0.6 s (about -23 N against a demonstrated -16 N), and the conditioned force at 0.6 s
  missed by -0.2 to +2.4 N (and by 3.1 N on seed 0); ``sensor_basis`` 45 or 60 instead of 30
  moved that error to -5.6 and -2.6 N on average.  With the slow approach (contact at about
  0.41 s) the fitted mean at 0.6 s is within 0.3 N of the demonstrations and the conditioned
  errors on the pilot sets were +0.30, +0.94, +0.87, +1.42, +0.54 N at 0.6 s and -0.41, -0.33,
  -0.33, -0.34, -0.30 N at 0.8 s.  The remaining bias at 0.6 s is the controller's: the
  measured force leads the conditioned mean by about 20 ms where it changes fast (pilot set 4,
  60 episodes: -3.3 N at 0.58 s against -5.05 N, -6.2 N at 0.63 s against -5.3 N).  The targets
  are the thesis's: -5 N at 0.6 s lies about 1.5 standard deviations from the demonstrated
  mean, -15 N at 0.8 s at the mean.

Settings (``TASKS``), chosen on pilots with demonstration seed 1 (sets recorded with seeds
1 + 1000 k + i; this benchmark's default seed 0 was not used to choose them, but its sets share
all episodes but one with seed 1's, so the pilot was not independent: ``--demo-seed 100000``,
which shares none, meets every target as well, ``scripts/results/bench_box_pushing_seed100000.json``
and the README): first 10 episodes
per condition, then ``--demo-seed 1`` at full size to choose between switching the correction at
a Mahalanobis distance of 4 (``alpha = 8``, the controller's default) and at the 99.9% quantile
of chi^2 with 8 degrees of freedom (``alpha = 13.06``): the default was as good or better
everywhere (mixture in band 87-96% against 81-90%; via-point correction 10.7% against 10.2%).

* 30 basis functions per channel family (20: one box-at-2-m primitive lagged its
  demonstrations by 1.5 sigma of the end-effector's x), ``velocity="analytic"`` (MuJoCo
  measures the instantaneous velocity; on the quad-link arm the forward and the backward
  difference rows leave early offsets of 2-3 joint standard deviations, of opposite signs, the
  analytic rows about 1), ``Lambda`` = (1e-6, 1e-4, 1 N^2);
* the correction controller with matrix PD gains ``omega^2 M``, ``2 omega M`` (``M`` the arm's
  inertia mid-movement, ``omega`` = 20 rad/s for box pushing, 40 for the via-points): diagonal
  per-joint gains of the same bandwidth destabilised the arm (box at 2 m: 0% success, the
  correction dominant 72% of the time); without any correction a box between the demonstrated
  positions is pushed to its target in 30% of the pilot episodes (after the impact the box
  slides ahead and the state leaves every primitive's distribution), with it in 100%;
* a single offset ``b = 0`` per primitive: a Gaussian prior with sigma_b = 0.1 s (5 offsets)
  lowered pilot success at the demonstrated positions from 100% to 70-80% (delayed offsets of
  the resting start are as likely as the true one and get selected).  On the shipped seed 0 the
  ``mixture_variants`` row measures them now: success as without (100 / 96 / 100% at 2 m / 3 m /
  uniform), but 15-20 points less of the time in band (78.7 / 70.9 / 76.7% against 93.6 / 90.4 /
  94.3%); the pilot's loss of success did not reproduce there, the setting was not re-chosen;
* for the via-point task, demonstrations with a posture spread of 0.15 rad (the demonstrator's
  default is 0.3): a Gaussian over joint trajectories fitted to the 0.3-rad set puts only
  55-65% of its own samples within 5 cm of both via-points (the demonstrations themselves are
  within 1 cm), so no controller that reproduces it can reach 95%; fitted to the 0.15-rad set,
  99.6% (joint spread still 0.08-0.16 rad against 1-2 mm in task space).  (Pilot: demonstration
  sets 1-2 with torque noise 1 N m.  On seed 0 with the shipped 5 N m this script measures 46.6%
  and 98.0%, ``promp_samples_meeting_via_points`` of ``quad_link_wide`` and ``quad_link``.)  The
  ``quad_link_wide`` row measures the 0.3-rad set (``TASKS`` set ``wide``) with the same settings;
* for the via-point task, demonstrations with a torque noise of 5 N m (the demonstrator's
  default is 1; the pilot above used 1): the controller's gains are the demonstrations'
  state-action regression, which learns feedback only when the demonstrations deviate and are
  corrected.  Pilot on demonstration sets 1 and 2 (50 episodes each): correction dominant
  12% of the steps with 1 N m, 5-6% with 3, 2-3% with 5 (success 98-100%), 1-2% with 8
  (success 90-96%; the pilot ran on ``QuadLinkViaPoint-v0``, whose end-effector reading was one
  physics substep stale, see the env's version history).

``--quick`` (a few episodes per condition) is the smoke test of
``tests/scripts/test_bench_box_pushing.py``; ``--demo-seed 1`` reruns the pilot's demonstrations.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from promp_gym.files import atomic_write_json  # noqa: E402
import promp_gym  # noqa: E402
from promp_gym.pipelines import build_model_free_policy, fit_primitive, merge_demonstrations  # noqa: E402
from promp_gym.demonstrations import collect_demonstration_sets, collect_demonstrations  # noqa: E402
from promp_gym.evaluation import wilson_interval  # noqa: E402
from promp_gym.policy import ProMPPolicy  # noqa: E402
from promp_gym.robots.planar_arm import forward_kinematics, jacobian  # noqa: E402
from promp_gym.tasks import TASKS  # noqa: E402

BOX = "promp_gym/BoxPushing-v1"
QUAD = "promp_gym/QuadLinkViaPoint-v1"
PRIMITIVES = ("box_2m", "box_3m", "no_box")
#: condition -> (env kwargs, reset box position, the demonstration set(s) of its band)
CONDITIONS = {
    "box_2m": ({}, 2.0, ("box_2m",)),
    "box_3m": ({}, 3.0, ("box_3m",)),
    "uniform": ({}, None, PRIMITIVES),
    "no_box": ({"no_box": True}, None, ("no_box",)),
}
#: diagnostic settings of the mixture (``mixture_variants``): the changes to ``TASKS``' controller
MIXTURE_VARIANTS = {"offsets": {"offset_std": 0.1, "n_offsets": 5}, "no_correction": {"correction": False}}
HEAVY_TARGETS = ((0.6, -5.0), (0.8, -15.0))
HEAVY_ACCURACY = 0.1 ** 2           # Sigma* of the force conditioning, N^2
#: diagnostic heavy-box set: the compliant pusher without the pressing mode (it only tracks its reference)
TRACKING_PUSHER = {"gain": 2.0}
TARGETS = {"success_demonstrated": 0.95, "success_uniform": 0.90, "in_band": 0.90, "force_in_band": 0.85,
           "force_error": 1.0, "via_success": 0.95, "correction_fraction": 0.05}
#: episode seeds per part (apart from the demonstrations' seeds and the fit's evaluation seeds 10,000,000+)
SEEDS = {"mixture": 20_000_000, "single": 20_000_000, "demonstrator": 21_000_000, "heavy": 22_000_000,
         "heavy_conditioned": 23_000_000, "quad_link": 24_000_000, "promp_samples": 25_000_000}


# ------------------------------------------------------------------ helpers
def ee_path(observations) -> np.ndarray:
    """End-effector (x, z) ``(..., T + 1, 2)`` from observations (forward kinematics of q)."""
    return forward_kinematics(np.asarray(observations)[..., :4])[..., :2]


def band(observations_list):
    """Mean and std ``(T + 1, 2)`` of the end-effector over demonstrations."""
    e = np.concatenate([ee_path(np.array([ep["observations"] for ep in d.episodes])) for d in observations_list])
    return e.mean(0), e.std(0)


def in_band(paths, mean, std):
    """(fraction of (episode, step, coordinate) inside mean +- 2 std, fraction of steps with both inside)."""
    inside = np.abs(paths - mean) <= 2 * std
    return float(inside.mean()), float(inside.all(-1).mean())


def rollouts(policy, env_kwargs, n, seed, box=None, deterministic=False):
    """``n`` episodes; returns observations ``(n, T + 1, obs_dim)``, final infos and selected primitives."""
    env = gym.make(policy.env_id, **env_kwargs)
    policy.seed(seed)
    policy.reset_statistics()
    obs_all, infos, selected = [], [], []
    try:
        for i in range(n):
            obs, _ = env.reset(seed=seed + i, options=None if box is None else {"box_position": box})
            state, done, episode = None, False, [obs]
            while not done:
                act, state = policy.predict(obs, state=state, deterministic=deterministic)
                obs, _, term, trunc, info = env.step(act)
                episode.append(obs)
                done = term or trunc
            obs_all.append(np.array(episode))
            infos.append(info)
            if policy.controller_name == "mixture":
                selected.append(int(policy.controller.selected_primitive[0]))
    finally:
        env.close()
    return np.array(obs_all), infos, selected


def success_summary(infos):
    k = int(sum(bool(i.get("is_success", False)) for i in infos))
    lo, hi = wilson_interval(k, len(infos))
    return {"episodes": len(infos), "success_rate": k / len(infos), "ci95": [lo, hi],
            "unstable": int(sum(bool(i.get("sim_unstable", False)) for i in infos))}


def box_condition(policy, name, n, seed, bands, ceilings):
    env_kwargs, box, _ = CONDITIONS[name]
    obs, infos, selected = rollouts(policy, env_kwargs, n, seed, box)
    mean, std = bands[name]
    frac, both = in_band(ee_path(obs), mean, std)
    row = {**success_summary(infos), "in_band": frac, "in_band_both": both,
           "correction_fraction": policy.correction_fraction, "demonstrator_in_band": ceilings[name],
           "max_path_error_mean": float(np.mean([i["max_path_error"] for i in infos])),
           "max_path_error_max": float(np.max([i["max_path_error"] for i in infos]))}
    if "box_error" in infos[0]:
        err = np.array([i["box_error"] for i in infos])
        row.update({"box_error_mean": float(err.mean()), "box_error_abs_max": float(np.abs(err).max())})
    if selected:
        row["selected_at_end"] = {p: selected.count(j) for j, p in enumerate(PRIMITIVES)}
    return row


def model_free_settings(kind):
    """The task's controller settings for a single primitive (no mixture-only keys)."""
    ctrl = dict(TASKS[BOX]["controller"])
    if kind == "model_free":
        for key in ("offset_mean", "offset_std", "n_offsets", "offsets", "memory"):
            ctrl.pop(key, None)
    return ctrl


def via_point_samples(promp, env, n, seed):
    """Fraction of ``n`` ProMP samples whose end-effector meets every via-point within the tolerance."""
    base = env.unwrapped
    z = base.via_steps / base.horizon
    x = promp.sample(n, z=z, rng=seed)
    ok = np.ones(n, dtype=bool)
    for k, target in enumerate(base.via_targets):
        ok &= np.linalg.norm(ee_path(x[:, k]) - target, axis=-1) <= base.tolerance
    return float(ok.mean())


def heavy_box_rows(heavy_set, fit_cfg, n, n_cond, seed):
    """Force band of the unconditioned primitive and the conditioned forces (acceptance 3)."""
    heavy_kwargs = dict(heavy_set.metadata["env_kwargs"])
    box_at = heavy_kwargs.pop("box_position")
    forces = np.array([ep["observations"][:, 9] for ep in heavy_set.episodes])
    f_mean, f_std = forces.mean(0), forces.std(0)
    promp = fit_primitive(heavy_set, BOX, **fit_cfg)
    policy = ProMPPolicy(promp, BOX, controller="model_free", seed=seed, env_kwargs=heavy_set.metadata["env_kwargs"],
                         **model_free_settings("model_free"))
    obs, infos, _ = rollouts(policy, heavy_kwargs, n, SEEDS["heavy"], box_at)
    inside = np.abs(obs[:, :, 9] - f_mean) <= 2 * f_std
    dt = promp.dt
    contact = int(round(0.6 / dt))
    steps = {t: int(round(t / dt)) for t, _ in HEAVY_TARGETS}
    row = {"demonstrator_kwargs": heavy_set.metadata["demonstrator_kwargs"], "episodes": n,
           "force_in_band": float(inside.mean()), "force_in_band_from_0.6s": float(inside[:, contact:].mean()),
           "correction_fraction": policy.correction_fraction,
           "box_displacement_max": float(np.max(np.abs([i["box_displacement"] for i in infos]))),
           "demonstrated_force": {str(t): {"mean": float(f_mean[s]), "std": float(f_std[s]),
                                           "median": float(np.median(forces[:, s])), "min": float(forces[:, s].min()),
                                           "max": float(forces[:, s].max())} for t, s in steps.items()},
           "unconditioned_force": {str(t): {"mean": float(obs[:, s, 9].mean()),
                                            "median": float(np.median(obs[:, s, 9]))} for t, s in steps.items()}}
    z = np.array([t for t, _ in HEAVY_TARGETS]) / promp.duration
    cond = promp
    for (t, target), zk in zip(HEAVY_TARGETS, z):
        cond = cond.condition(zk, s=[target], sensors=[0], cov=HEAVY_ACCURACY)
    m0, m1 = promp.state_distribution(z)[0], cond.state_distribution(z)[0]
    sl = promp.channel_slices()
    conditioned = ProMPPolicy(cond, BOX, controller="model_free", seed=seed, env_kwargs=heavy_set.metadata["env_kwargs"],
                              **model_free_settings("model_free"))
    obs_c, _, _ = rollouts(conditioned, heavy_kwargs, n_cond, SEEDS["heavy_conditioned"], box_at)
    row["conditioned"] = {
        "episodes": n_cond, "correction_fraction": conditioned.correction_fraction,
        "targets": {str(t): {"target": target, "mean_measured": float(obs_c[:, steps[t], 9].mean()),
                             "median_measured": float(np.median(obs_c[:, steps[t], 9])),
                             "std_measured": float(obs_c[:, steps[t], 9].std()),
                             "error": float(obs_c[:, steps[t], 9].mean() - target),
                             "model_force_before": float(m0[k, sl["s"]][0]), "model_force_after": float(m1[k, sl["s"]][0]),
                             "model_torque_change": (m1[k, sl["u"]] - m0[k, sl["u"]]).tolist(),
                             "statics_torque_change": (-jacobian(m0[k, sl["q"]])[:2].T
                                                       @ (m1[k, sl["s"]] - m0[k, sl["s"]])).tolist(),
                             "demonstrated_force_torque_correlation": [
                                 float(np.corrcoef(forces[:, steps[t]], np.array([ep["actions"][steps[t], j] for ep in heavy_set.episodes]))[0, 1])
                                 for j in range(4)]}
                    for k, (t, target) in enumerate(HEAVY_TARGETS)}}
    return row


def joint_spread_ratio(repro_obs, demo_set, promp, dt, n_dof=4, from_time=0.2):
    """Per joint, the mean over ``t >= from_time`` of the reproductions' position std over (a) the
    demonstrations' and (b) the fitted ProMP's own std: how much of the demonstrated joint spread
    the controller reproduces (1 = all of it)."""
    demo = np.array(demo_set.positions())[..., :n_dof]
    rep = np.asarray(repro_obs, dtype=float)[..., :n_dof]
    k = int(round(from_time / dt))
    z = np.arange(rep.shape[1]) / (rep.shape[1] - 1)
    _, cov = promp.state_distribution(z, dt=dt)
    promp_std = np.sqrt(np.einsum("tii->ti", cov)[:, :n_dof])
    s_rep = rep.std(axis=0, ddof=1)[k:]
    return {"over_demonstrations": (s_rep / demo.std(axis=0, ddof=1)[k:]).mean(axis=0).tolist(),
            "over_promp": (s_rep / promp_std[k:]).mean(axis=0).tolist(), "from_time": from_time}


def quad_link_rows(policy, n, seed, samples, demo_set=None):
    out = {}
    for label, correction in (("", True), ("no_correction_", False)):
        pol = policy if correction else ProMPPolicy(policy.promp, QUAD, controller="model_free",
                                                    **{**policy.controller_kwargs, "correction": False})
        obs, infos, _ = rollouts(pol, {}, n, seed)
        dist = np.array([i["via_distances"] for i in infos])
        summary = success_summary(infos)
        if correction:
            out.update({**summary, "correction_fraction": pol.correction_fraction,
                        "via_distance_mean": np.nanmean(dist, axis=0).tolist(),
                        "via_distance_max": np.nanmax(dist, axis=0).tolist()})
            if demo_set is not None:
                out["joint_spread_ratio"] = joint_spread_ratio(obs, demo_set, policy.promp, demo_set.dt)
                # the same without the controller's sampled action noise: how much of the spread it adds
                det_obs, _, _ = rollouts(pol, {}, n, seed, deterministic=True)
                out["joint_spread_ratio_deterministic"] = joint_spread_ratio(det_obs, demo_set, policy.promp,
                                                                             demo_set.dt)
        else:
            out[label + "success_rate"] = summary["success_rate"]
    env = gym.make(QUAD)
    out["promp_samples_meeting_via_points"] = via_point_samples(policy.promp, env, samples, SEEDS["promp_samples"])
    out["tolerance"] = float(env.unwrapped.tolerance)
    env.close()
    return out


# ------------------------------------------------------------------ the parts
def run(quick: bool, demo_seed: int) -> dict:
    n = 5 if quick else 100
    n_cond = 3 if quick else 20
    n_ceiling = 3 if quick else 100
    samples = 200 if quick else 2000
    t0 = time.perf_counter()
    result = {"settings": {"quick": quick, "demo_seed": demo_seed, "episodes": n, "conditioned_episodes": n_cond,
                           "box_fit": TASKS[BOX]["fit"], "box_controller": TASKS[BOX]["controller"],
                           "quad_link_fit": TASKS[QUAD]["fit"], "quad_link_controller": TASKS[QUAD]["controller"],
                           "heavy_targets": HEAVY_TARGETS, "heavy_accuracy_N2": HEAVY_ACCURACY,
                           "targets": TARGETS, "seeds": SEEDS},
              "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                          "cpus": os.cpu_count()}}

    # demonstrations and the ceilings of the band test
    sets = collect_demonstration_sets(BOX, seed=demo_seed)
    bands = {name: band([sets[s] for s in cfg[2]]) for name, cfg in CONDITIONS.items()}
    ceilings = {}
    for k, (name, (env_kwargs, box, _)) in enumerate(CONDITIONS.items()):
        kwargs = dict(env_kwargs, **({} if box is None else {"box_position": box}))
        fresh = collect_demonstrations(BOX, n=n_ceiling, seed=SEEDS["demonstrator"] + 100_000 * k, env_kwargs=kwargs)
        obs = np.array([ep["observations"] for ep in fresh.episodes])
        frac, both = in_band(ee_path(obs), *bands[name])
        ceilings[name] = {"in_band": frac, "in_band_both": both, "episodes": n_ceiling,
                          "success_rate": fresh.success_rate()}
    result["demonstrations"] = {name: {"episodes": len(d), "seed": d.metadata["seed"],
                                       "success_rate": d.success_rate()} for name, d in sets.items()}

    # acceptance 2: the mixture
    mixture, _, _, _ = build_model_free_policy(BOX, [sets[p] for p in PRIMITIVES], seed=demo_seed)
    result["mixture"] = {name: box_condition(mixture, name, n, SEEDS["mixture"] + 100_000 * k, bands, ceilings)
                         for k, name in enumerate(CONDITIONS)}
    print("mixture done", round(time.perf_counter() - t0), "s", flush=True)

    # diagnostics of two settings of the mixture (same primitives, same episode seeds): time offsets
    # switched on (the pilot that turned them off is in the module docstring), and the correction off
    # (what adapts the push to a box between the demonstrated positions)
    result["mixture_variants"] = {}
    for variant, change in MIXTURE_VARIANTS.items():
        policy = ProMPPolicy(mixture.primitives, BOX, controller="mixture", seed=demo_seed,
                             **{**TASKS[BOX]["controller"], **change})
        result["mixture_variants"][variant] = {
            "controller_change": change,
            **{name: box_condition(policy, name, n, SEEDS["mixture"] + 100_000 * k, bands, ceilings)
               for k, name in enumerate(CONDITIONS) if name != "no_box"}}
    print("mixture variants done", round(time.perf_counter() - t0), "s", flush=True)

    # acceptance 5: one primitive on all demonstrations
    fit_cfg = {k: v for k, v in TASKS[BOX]["fit"].items() if k not in ("kind", "primitives", "seed", "eval_env_kwargs")}
    single_promp = fit_primitive(merge_demonstrations([sets[p] for p in PRIMITIVES]), BOX, **fit_cfg)
    single = ProMPPolicy(single_promp, BOX, controller="model_free", seed=demo_seed, **model_free_settings("model_free"))
    result["single"] = {name: box_condition(single, name, n, SEEDS["single"] + 100_000 * k, bands, ceilings)
                        for k, name in enumerate(CONDITIONS)}
    print("single done", round(time.perf_counter() - t0), "s", flush=True)

    # acceptance 3: heavy box (and, as a diagnostic, demonstrations of a pusher that only tracks its reference)
    result["heavy_box"] = heavy_box_rows(sets["heavy_box"], fit_cfg, n, n_cond, demo_seed)
    heavy_cfg = TASKS[BOX]["demonstration_sets"]["heavy_box"]
    tracking_set = collect_demonstrations(BOX, n=heavy_cfg["n_demos"], seed=sets["heavy_box"].metadata["seed"],
                                          env_kwargs=heavy_cfg["env_kwargs"], demonstrator_kwargs=TRACKING_PUSHER)
    result["heavy_box_tracking"] = heavy_box_rows(tracking_set, fit_cfg, n, n_cond, demo_seed)
    print("heavy box done", round(time.perf_counter() - t0), "s", flush=True)

    # acceptance 4: quad-link via-points
    quad, qsets, _, _ = build_model_free_policy(QUAD, seed=demo_seed)
    result["quad_link"] = quad_link_rows(quad, n, SEEDS["quad_link"], samples, demo_set=qsets[0])
    result["quad_link"]["demonstrator_kwargs"] = qsets[0].metadata["demonstrator_kwargs"]
    wide_set = collect_demonstration_sets(QUAD, ["wide"], seed=demo_seed)["wide"]
    wide, _, _, _ = build_model_free_policy(QUAD, [wide_set], seed=demo_seed)
    result["quad_link_wide"] = quad_link_rows(wide, n, SEEDS["quad_link"], samples, demo_set=wide_set)
    result["quad_link_wide"]["demonstrator_kwargs"] = wide_set.metadata["demonstrator_kwargs"]
    print("quad link done", round(time.perf_counter() - t0), "s", flush=True)

    result["acceptance"] = acceptance(result)
    result["wall_time_s"] = time.perf_counter() - t0
    return result


def acceptance(r) -> dict:
    mix, heavy, quad = r["mixture"], r["heavy_box"], r["quad_link"]
    forces = heavy["conditioned"]["targets"]
    checks = {
        "2_success_demonstrated_positions": (min(mix["box_2m"]["success_rate"], mix["box_3m"]["success_rate"]),
                                             ">=", TARGETS["success_demonstrated"]),
        "2_success_uniform": (mix["uniform"]["success_rate"], ">=", TARGETS["success_uniform"]),
        "2_in_band": (min(mix[c]["in_band"] for c in ("box_2m", "box_3m", "uniform")), ">=", TARGETS["in_band"]),
        "3_force_in_band": (heavy["force_in_band"], ">=", TARGETS["force_in_band"]),
        "3_force_error_N": (max(abs(v["error"]) for v in forces.values()), "<=", TARGETS["force_error"]),
        "4_via_point_success": (quad["success_rate"], ">=", TARGETS["via_success"]),
        "4_correction_fraction": (quad["correction_fraction"], "<=", TARGETS["correction_fraction"]),
    }
    out = {k: {"value": v, "target": f"{op} {t}", "met": bool(v >= t if op == ">=" else v <= t)}
           for k, (v, op, t) in checks.items()}
    out["5_single_vs_mixture_success"] = {c: {"mixture": mix[c]["success_rate"], "single": r["single"][c]["success_rate"]}
                                          for c in CONDITIONS}
    return out


def _print(r):
    print(f"{'condition':<10} {'policy':<8} {'success':>8} {'in band':>8} {'(both)':>7} {'demo':>6} {'corr.':>6}")
    for policy in ("mixture", "single"):
        for c, row in r[policy].items():
            print(f"{c:<10} {policy:<8} {100 * row['success_rate']:>7.1f}% {100 * row['in_band']:>7.1f}% "
                  f"{100 * row['in_band_both']:>6.1f}% {100 * row['demonstrator_in_band']['in_band']:>5.1f}% "
                  f"{100 * row['correction_fraction']:>5.1f}%")
    for variant, rows in r.get("mixture_variants", {}).items():
        print(f"mixture, {variant} {rows['controller_change']}: " + ", ".join(
            f"{c} {100 * row['success_rate']:.0f}% (corr. {100 * row['correction_fraction']:.1f}%)"
            for c, row in rows.items() if c != "controller_change"))
    for key in ("heavy_box", "heavy_box_tracking"):
        h = r[key]
        print(f"{key}: force in band {100 * h['force_in_band']:.1f}% (from 0.6 s: {100 * h['force_in_band_from_0.6s']:.1f}%), "
              f"correction {100 * h['correction_fraction']:.1f}%")
        for t, v in h["conditioned"]["targets"].items():
            print(f"  conditioned F_x({t} s) = {v['target']} N: measured mean {v['mean_measured']:.2f} N "
                  f"(median {v['median_measured']:.2f}, error {v['error']:+.2f} N; model {v['model_force_before']:.1f} -> "
                  f"{v['model_force_after']:.1f} N)")
    for key in ("quad_link", "quad_link_wide"):
        q = r[key]
        print(f"{key}: success {100 * q['success_rate']:.1f}%, correction {100 * q['correction_fraction']:.2f}%, "
              f"without correction {100 * q['no_correction_success_rate']:.1f}%, ProMP samples meeting both "
              f"via-points {100 * q['promp_samples_meeting_via_points']:.1f}%")
        if "joint_spread_ratio" in q:
            js = q["joint_spread_ratio"]
            jd = q["joint_spread_ratio_deterministic"]
            print(f"  joint spread of the reproductions (t >= {js['from_time']} s) over the demonstrations' "
                  f"{[round(v, 2) for v in js['over_demonstrations']]}, over the ProMP's "
                  f"{[round(v, 2) for v in js['over_promp']]}; without the action noise "
                  f"{[round(v, 2) for v in jd['over_demonstrations']]}")
    for k, v in r["acceptance"].items():
        if "met" in v:
            print(f"{k:<36} {v['value']:.4g} (target {v['target']}): {'met' if v['met'] else 'MISSED'}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", required=True, help="output file")
    parser.add_argument("--quick", action="store_true", help="a few episodes per condition (smoke test)")
    parser.add_argument("--demo-seed", type=int, default=0, help="seed of the demonstration sets (1: the pilot's)")
    args = parser.parse_args(argv)
    result = run(args.quick, args.demo_seed)
    folder = os.path.dirname(os.path.abspath(args.json))
    os.makedirs(folder, exist_ok=True)
    atomic_write_json(args.json, result, indent=2)
    _print(result)
    print(f"-> {args.json} ({result['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
