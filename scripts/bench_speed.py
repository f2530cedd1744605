#!/usr/bin/env python
"""Speed benchmark: promp_gym next to movement-primitives on one 7-DoF problem.

Problem (fixed, seeded): 7 DoFs, 15 basis functions per DoF, 20 synthetic smooth
random demonstrations of 1000 steps each (``dt`` = 2 ms).  Measured with
timeit-style repeats (median and min of ``--repeats`` repeats, each repeat timing a
calibrated number of calls):

promp_gym
  fit                   ``ProMP.fit(demos, n_basis=15, dt=dt)``
  condition             ``promp.condition(z, q=q, cov=c)`` on all 7 joint positions at one phase
  controller_gains      ``ModelBasedController(promp, LinearDynamics.double_integrator(7, dt, noise_std))``
                        (construction precomputes the gains of every step of the horizon)
  controller_step       ``controller.act(y, t)`` for one state of shape (14,), gains precomputed;
                        two variants are reported next to it: with an ``rng`` passed in, and
                        ``deterministic=True``

movement_primitives (optional benchmark extra, same data)
  fit_ridge             ``ProMP.weights`` (its per-demonstration ridge regression) for every
                        demonstration, then the sample mean and covariance of the weights and
                        ``from_weight_distribution`` -- the algorithm ``promp_gym.ProMP.fit`` runs
  fit_imitate           ``ProMP.imitate`` (its EM learner; 3 repeats, 4.3 s median and up to 21 s
                        in the shipped JSON, several GB of memory for this problem; skipped with
                        ``--quick``)
  condition             ``ProMP.condition_position`` on all 7 positions at the same phase

Usage::

    python scripts/bench_speed.py --json bench_speed.json [--repeats 7] [--quick]

``--quick`` keeps the problem size, lowers repeats and calibration time and skips the
EM fit of movement-primitives; it is the smoke test and finishes in a few seconds.
The script does not set any environment variable; it records the BLAS build and, if
``threadpoolctl`` is installed, the thread pools it finds.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import io
import math
import os
import platform
import sys
import time
import timeit

import numpy as np

from promp_gym.files import atomic_write_json
import promp_gym
from promp_gym.control import ModelBasedController

N_DOF = 7
N_BASIS = 15
N_DEMOS = 20
N_STEPS = 1000
DT = 0.002
NOISE_STD = 0.1          # plant control-noise std of the double integrator
COND_PHASE = 0.5         # phase of the via-point
COND_VAR = 1e-4          # variance of the desired positions (1 cm std)
COND_OFFSET = 0.05       # the via-point lies this far from demonstration 0 (rad)
ACT_STEP = 500           # time index of the benchmarked controller step

TARGET_COND_MS = 0.1
TARGET_STEP_US = 25.0


# ----------------------------------------------------------------------------- data
def make_demos(seed: int, n_demos: int = N_DEMOS, n_steps: int = N_STEPS, n_dof: int = N_DOF) -> np.ndarray:
    """Smooth random demonstrations ``(n_demos, n_steps, n_dof)``.

    Each DoF is an offset plus a sum of four sine harmonics over the normalised time;
    a shared random shape is perturbed per demonstration (amplitudes, offset and a small
    common time warp), which gives correlated, smooth variation across demonstrations.
    """
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_steps)
    harmonics = np.arange(1, 5)
    shape = rng.normal(0.0, 1.0, (n_dof, harmonics.size)) / harmonics
    offset = rng.normal(0.0, 0.5, n_dof)
    out = np.empty((n_demos, n_steps, n_dof))
    for i in range(n_demos):
        coef = shape + rng.normal(0.0, 0.1, shape.shape) / harmonics
        warp = 1.0 + rng.normal(0.0, 0.03)
        u = s ** warp                                  # monotone warp of [0, 1]
        sines = np.sin(np.pi * u[:, None] * harmonics)  # (T, H)
        out[i] = offset + rng.normal(0.0, 0.05, n_dof) + sines @ coef.T
    return out


# --------------------------------------------------------------------------- timing
def measure(fn, repeats: int, min_time: float, warmup: bool = True) -> dict:
    """timeit-style: calibrate ``number`` so one repeat lasts >= ``min_time`` s, then repeat.

    Returns per-call seconds (median, min, max over the repeats) with the same numbers in
    ms and us.  Garbage collection is off while timing, as in :mod:`timeit`.
    """
    timer = timeit.Timer(fn)
    if warmup:
        fn()
    number = 1
    if min_time > 0:
        for number in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000):
            if timer.timeit(number) >= min_time:
                break
    per_call = np.array(timer.repeat(repeat=repeats, number=number)) / number
    return _stats(per_call, number)


def _stats(per_call, number) -> dict:
    per_call = np.asarray(per_call, dtype=float)
    med, mn, mx = float(np.median(per_call)), float(per_call.min()), float(per_call.max())
    return {"median_s": med, "min_s": mn, "max_s": mx,
            "median_ms": med * 1e3, "min_ms": mn * 1e3,
            "median_us": med * 1e6, "min_us": mn * 1e6,
            "number": int(number), "repeats": int(per_call.size)}


# ------------------------------------------------------------------------ promp_gym
def bench_promp_gym(demos: np.ndarray, q_star: np.ndarray, repeats: int, min_time: float) -> tuple[dict, dict]:
    demo_list = list(demos)
    out: dict = {}
    out["fit"] = measure(lambda: promp_gym.ProMP.fit(demo_list, n_basis=N_BASIS, dt=DT), repeats, min_time)
    promp = promp_gym.ProMP.fit(demo_list, n_basis=N_BASIS, dt=DT)

    out["condition"] = measure(lambda: promp.condition(COND_PHASE, q=q_star, cov=COND_VAR), repeats, min_time)
    cond = promp.condition(COND_PHASE, q=q_star, cov=COND_VAR)

    def build():
        return ModelBasedController(promp, promp_gym.LinearDynamics.double_integrator(N_DOF, DT, noise_std=NOISE_STD))

    out["controller_gains"] = measure(build, repeats, min_time)
    ctrl = build()
    y = np.concatenate([demos[0, ACT_STEP], (demos[0, ACT_STEP + 1] - demos[0, ACT_STEP]) / DT])
    out["controller_step"] = measure(lambda: ctrl.act(y, ACT_STEP), repeats, min_time)
    rng = np.random.default_rng(1)
    out["controller_step_with_rng"] = measure(lambda: ctrl.act(y, ACT_STEP, rng=rng), repeats, min_time)
    out["controller_step_deterministic"] = measure(lambda: ctrl.act(y, ACT_STEP, deterministic=True),
                                                   repeats, min_time)

    s = np.linspace(0.0, 1.0, N_STEPS)
    mean_traj = promp.position_basis(s) @ promp.weight_mean
    cond_q = (promp.position_basis(np.array([COND_PHASE])) @ cond.weight_mean)[0]
    u = ctrl.act(y, ACT_STEP, deterministic=True)
    checks = {
        "fit_mean_rmse_vs_demo_mean": float(np.sqrt(np.mean((mean_traj - demos.mean(axis=0)) ** 2))),
        "condition_max_abs_error": float(np.max(np.abs(cond_q - q_star))),
        "controller_horizon": int(ctrl.horizon),
        "controller_injects_noise": bool(np.any(ctrl._noise_chol)),
        "controller_action_finite": bool(np.all(np.isfinite(u))),
    }
    out["basis"] = {"kind": promp.basis.kind, "n_basis": promp.basis.n_basis, "width_h": promp.basis.width,
                    "centers": [float(promp.basis.centers[0]), float(promp.basis.centers[-1])],
                    "normalized": True, "regularization": "ridge 1e-12, inverse-Wishart MAP covariance"}
    return out, checks


# -------------------------------------------------------------- movement_primitives
def bench_movement_primitives(demos: np.ndarray, q_star: np.ndarray, repeats: int, min_time: float,
                              run_imitate: bool, imitate_repeats: int) -> tuple[dict, dict]:
    try:
        import movement_primitives
        from movement_primitives.promp import ProMP as MPProMP
    except Exception as exc:  # optional extra: record and skip
        return {"available": False, "error": f"{type(exc).__name__}: {exc}"}, {}

    n, t, d = demos.shape
    phases = np.linspace(0.0, 1.0, t)
    out: dict = {"available": True, "version": getattr(movement_primitives, "__version__", "unknown")}
    probe = MPProMP(d, n_weights_per_dim=N_BASIS)
    h = -1.0 / (8.0 * N_BASIS ** 2 * np.log(0.7))  # its _rbfs_1d_sequence with overlap=0.7
    out["basis"] = {"kind": "gaussian (normalised RBF)", "n_weights_per_dim": N_BASIS, "width_h": float(h),
                    "overlap": 0.7, "centers": [float(probe.centers[0]), float(probe.centers[-1])],
                    "normalized": True, "time": "t / max(t) (phases 0..1)"}

    def fit_ridge():
        # movement_primitives normalises the time array in place: give it a copy
        mp = MPProMP(d, n_weights_per_dim=N_BASIS)
        w = np.array([mp.weights(phases.copy(), y, lmbda=1e-12) for y in demos])
        return mp.from_weight_distribution(w.mean(axis=0), np.cov(w, rowvar=False))

    out["fit_ridge"] = measure(fit_ridge, repeats, min_time)
    out["fit_ridge"]["what"] = "ProMP.weights per demonstration (lmbda=1e-12) + np.mean/np.cov"
    mp = fit_ridge()

    y_cov = COND_VAR * np.eye(d)
    out["condition"] = measure(lambda: mp.condition_position(q_star, y_cov=y_cov, t=COND_PHASE, t_max=1.0),
                               repeats, min_time)
    cond = mp.condition_position(q_star, y_cov=y_cov, t=COND_PHASE, t_max=1.0)

    if run_imitate:
        per_call, iters = [], []
        for _ in range(imitate_repeats):
            em = MPProMP(d, n_weights_per_dim=N_BASIS)
            ts = np.tile(phases, (n, 1))
            buf = io.StringIO()
            gc.collect()
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(buf):
                em.imitate(ts, demos, verbose=1)
            per_call.append(time.perf_counter() - t0)
            iters.append(buf.getvalue().count("Iteration"))
            del em, ts
            gc.collect()
        out["fit_imitate"] = _stats(per_call, 1)
        out["fit_imitate"]["what"] = "ProMP.imitate (EM, n_iter<=1000, min_delta=1e-5)"
        out["fit_imitate"]["em_iterations"] = iters
    else:
        out["fit_imitate"] = {"skipped": "quick mode (EM needs seconds to tens of seconds and several GB here)"}

    checks = {
        "fit_mean_rmse_vs_demo_mean": float(np.sqrt(np.mean((mp.mean_trajectory(phases.copy())
                                                             - demos.mean(axis=0)) ** 2))),
        "condition_max_abs_error": float(np.max(np.abs(
            cond.mean_trajectory(np.array([0.0, COND_PHASE, 1.0]))[1] - q_star))),
    }
    return out, checks


# ------------------------------------------------------------------------- metadata
def environment_info() -> dict:
    info = {"python": sys.version.split()[0], "platform": platform.platform(), "machine": platform.machine(),
            "cpu_count": os.cpu_count(), "numpy": np.__version__, "promp_gym": promp_gym.__version__,
            "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}
    try:
        import scipy
        info["scipy"] = scipy.__version__
    except ImportError:  # pragma: no cover - scipy is a dependency
        pass
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        info["numpy_blas"] = {k: blas.get(k) for k in ("name", "version", "openblas configuration")}
    except Exception:
        info["numpy_blas"] = None
    try:
        import threadpoolctl
        info["threadpoolctl"] = [{k: p.get(k) for k in ("user_api", "internal_api", "num_threads",
                                                        "version", "architecture")}
                                 for p in threadpoolctl.threadpool_info()]
    except ImportError:
        info["threadpoolctl"] = None
    return info


# ---------------------------------------------------------------------------- report
def _fmt(entry, unit):
    if not entry or "median_s" not in entry:
        return "-", "-"
    scale = {"ms": 1e3, "us": 1e6}[unit]
    return f"{entry['median_s'] * scale:.4g} {unit}", f"{entry['min_s'] * scale:.4g} {unit}"


def print_table(pg: dict, mp: dict) -> None:
    rows = [("fit (20 demos x 1000 steps)", "fit", "fit_ridge", "ms"),
            ("fit, movement_primitives EM (imitate)", None, "fit_imitate", "ms"),
            ("condition, 7 positions at one phase", "condition", "condition", "us"),
            ("controller gains, whole horizon", "controller_gains", None, "ms"),
            ("controller step act(y, t)", "controller_step", None, "us"),
            ("  act(y, t, rng=rng)", "controller_step_with_rng", None, "us"),
            ("  act(y, t, deterministic=True)", "controller_step_deterministic", None, "us")]
    head = f"{'operation':40s} {'promp_gym median':>17s} {'min':>11s} {'movement_prim. median':>22s} {'min':>11s}"
    print(head)
    print("-" * len(head))
    for label, kp, km, unit in rows:
        a = _fmt(pg.get(kp), unit) if kp else ("-", "-")
        if km and mp.get(km, {}).get("skipped"):
            b = ("skipped", "-")
        else:
            b = _fmt(mp.get(km), unit) if km and mp.get("available") else ("-", "-")
        print(f"{label:40s} {a[0]:>17s} {a[1]:>11s} {b[0]:>22s} {b[1]:>11s}")
    if not mp.get("available"):
        print(f"movement_primitives not importable: {mp.get('error')}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT", help="write the results to this JSON file")
    ap.add_argument("--repeats", type=int, default=7, help="timeit repeats per measurement (default 7)")
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: 3 repeats, short calibration, no movement-primitives EM fit")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic demonstrations")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    repeats = min(args.repeats, 3) if args.quick else args.repeats
    min_time = 0.01 if args.quick else 0.2
    imitate_repeats = min(repeats, 3)

    demos = make_demos(args.seed)
    q_star = demos[0, int(round(COND_PHASE * (N_STEPS - 1)))] + COND_OFFSET
    settings = {
        "n_dof": N_DOF, "n_basis": N_BASIS, "n_demos": N_DEMOS, "n_steps": N_STEPS, "dt": DT,
        "seed": args.seed, "quick": bool(args.quick), "repeats": repeats, "min_repeat_time_s": min_time,
        "statistic_for_targets": "median",
        "demonstrations": "offset + 4 sine harmonics per DoF, per-demo random amplitudes/offset/time warp",
        "condition": {"phase": COND_PHASE, "dofs": "all 7 positions", "cov": COND_VAR,
                      "q": "demo 0 at the phase + %g" % COND_OFFSET},
        "dynamics": {"kind": "double_integrator", "noise_std": NOISE_STD, "velocity": "forward"},
        "controller_step": {"t": ACT_STEP, "state_shape": [2 * N_DOF]},
        "gc_during_timing": "disabled (timeit default)",
        "environment": environment_info(),
    }
    pg, pg_checks = bench_promp_gym(demos, q_star, repeats, min_time)
    mp, mp_checks = bench_movement_primitives(demos, q_star, repeats, min_time,
                                              run_imitate=not args.quick, imitate_repeats=imitate_repeats)
    pg["checks"] = pg_checks
    if mp.get("available"):
        mp["checks"] = mp_checks

    fit_mp = None
    if mp.get("available"):
        candidates = [mp[k]["median_s"] for k in ("fit_ridge", "fit_imitate") if "median_s" in mp.get(k, {})]
        fit_mp = min(candidates)
    targets = {
        "conditioning_ms<=0.1": bool(pg["condition"]["median_ms"] <= TARGET_COND_MS),
        # against the fastest movement_primitives fit measured (its ridge path, same algorithm);
        # null when movement_primitives is not installed
        "fit_faster_than_mp": None if fit_mp is None else bool(pg["fit"]["median_s"] < fit_mp),
        "controller_step_us<=25": bool(pg["controller_step"]["median_us"] <= TARGET_STEP_US),
    }
    result = {"settings": settings, "promp_gym": pg, "movement_primitives": mp, "targets": targets,
              "target_values": {"conditioning_ms": pg["condition"]["median_ms"],
                                "fit_ms": pg["fit"]["median_ms"],
                                "fit_mp_fastest_ms": None if fit_mp is None else fit_mp * 1e3,
                                "controller_step_us": pg["controller_step"]["median_us"]}}

    print(f"promp_gym speed benchmark: {N_DOF} DoF x {N_BASIS} basis, {N_DEMOS} demos x {N_STEPS} steps, "
          f"dt={DT}, repeats={repeats}{' (quick)' if args.quick else ''}")
    print(f"  promp_gym basis: Gaussian h={pg['basis']['width_h']:.4g}, centres in "
          f"[{pg['basis']['centers'][0]:.4g}, {pg['basis']['centers'][1]:.4g}]")
    if mp.get("available"):
        print(f"  movement_primitives {mp['version']} basis: n_weights_per_dim={N_BASIS}, "
              f"h={mp['basis']['width_h']:.4g} (overlap 0.7), centres in [0, 1]")
    print()
    print_table(pg, mp)
    print()
    for k, v in targets.items():
        print(f"target {k:26s} {'n/a' if v is None else ('met' if v else 'MISSED')}")

    def _clean(o):
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: _clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [_clean(v) for v in o]
        return o

    out_dir = os.path.dirname(os.path.abspath(args.json))
    os.makedirs(out_dir, exist_ok=True)
    atomic_write_json(args.json, _clean(result), indent=2)
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
