#!/usr/bin/env python
"""Does the angle ProMP's miss grow with the demonstrated spread of angles?  (issue 5, acceptance 1)

``scripts/bench_hockey.py`` traces the angle ProMP's excess distance spread to the blade's impact
speed: a nonlinear function of the weights whose second-order part the Gaussian's samples no
longer cancel (:func:`promp_gym.experiments.hockey.impact_speed_diagnosis`).  For velocity
vectors turned over angles of spread ``s`` that part grows like ``s^2``, so the miss should
shrink quickly with a narrower angle set.  This script checks that, as a diagnosis only (the
benchmark's angle set stays the task's [-20, 20] degrees): for each half-range ``h`` of
``--half-ranges`` it records ten angle-set demonstrations with target angles uniform in
``[-h, h]`` at 1.5 m (the task's angle-set seeds, ``seed + 1000 + i``, so ``h = 20`` is the
benchmark's angle set), fits the ProMP (``N_BASIS`` bases) and plays back, open loop through the
stiff reference loop and without the stochastic controller
(:func:`~promp_gym.experiments.hockey.playback`), each demonstration's own fit and ``--n``
samples of the ProMP (``default_rng([seed, 3, h])``).  Per ``h``: the demonstrations' angle
spread and angle-set cost, the fits' and the samples' cost over the demonstrations' cost, their
distance spreads, and the impact-speed diagnosis.

Usage::

    OMP_NUM_THREADS=1 python scripts/diagnose_hockey_angle_spread.py --json OUT [--seed 0]
        [--half-ranges 5 10 20] [--n 200]

The measured numbers are in ``scripts/bench_hockey.py``'s docstring.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from promp_gym.files import atomic_write_json  # noqa: E402
import promp_gym.experiments.hockey as hx  # noqa: E402
from promp_gym.core.promp import ProMP  # noqa: E402
from promp_gym.demonstrations import SET_SEED_STRIDE, collect_demonstrations  # noqa: E402
from promp_gym.tasks import TASKS  # noqa: E402
from promp_gym.tasks.hockey.env import HockeyEnv  # noqa: E402


def angle_set(seed: int, half_range: float):
    """Ten angle-set demonstrations with targets in [-half_range, half_range] degrees, the task's seeds."""
    cfg = TASKS[hx.ENV_ID]["demonstration_sets"]
    k = list(cfg).index("angle")
    env_kwargs = {**cfg["angle"]["env_kwargs"], "goal_angle_range": (-float(half_range), float(half_range))}
    return collect_demonstrations(hx.ENV_ID, n=int(cfg["angle"]["n_demos"]), seed=int(seed) + SET_SEED_STRIDE * k,
                                  env_kwargs=env_kwargs, demonstrator_kwargs=cfg["angle"].get("demonstrator_kwargs"))


def measure(seed: int, half_range: float, n: int) -> dict:
    ds = angle_set(seed, half_range)
    demo = hx.stats(hx.episode_rows(ds))
    fit = {"n_basis": hx.N_BASIS, "dt": ds.dt}
    promp = ProMP.fit(ds.positions(), **fit)
    own = hx.own_fits(ds.positions(), **fit)
    rng = np.random.default_rng([int(seed), 3, int(round(10 * half_range))])
    samples = rng.multivariate_normal(promp.weight_mean, promp.weight_cov, int(n))
    env = HockeyEnv(kp=hx.TRACKING_GAINS[0], kd=hx.TRACKING_GAINS[1])
    out = hx.fits_and_samples(env, promp, own, samples)
    env.close()
    rows, speed = {k: out[k] for k in ("demo_fits", "promp_samples")}, out["impact_speed"]
    base = demo["angle_cost"]["mean"]
    return {"half_range_deg": float(half_range), "demo_angle_std_deg": demo["angle"]["std"],
            "demo_angle_cost": base, "demo_distance": demo["distance"],
            "over_demo_cost": {k: r["angle_cost"]["mean"] / base for k, r in rows.items()},
            "distance": {k: r["distance"] for k, r in rows.items()},
            "impact_speed": speed}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, metavar="OUT")
    ap.add_argument("--seed", type=int, default=0, help="demonstration seed (default 0, the benchmark's)")
    ap.add_argument("--half-ranges", type=float, nargs="+", default=[5.0, 10.0, 20.0],
                    help="half-ranges (degrees) of the angle set's targets (default 5 10 20)")
    ap.add_argument("--n", type=int, default=200, help="ProMP samples played back per half-range (default 200)")
    args = ap.parse_args(argv)
    if args.n < 3:
        ap.error(f"--n must be at least 3, got {args.n}")
    if any(not 0 < h <= 30 for h in args.half_ranges):
        ap.error(f"--half-ranges must lie in (0, 30] degrees (the table's range), got {args.half_ranges}")
    t0 = time.perf_counter()
    rows = [measure(args.seed, h, args.n) for h in args.half_ranges]
    result = {"env_id": hx.ENV_ID, "settings": {"seed": args.seed, "half_ranges": args.half_ranges, "n": args.n,
                                                 "n_basis": hx.N_BASIS, "tracking_gains": list(hx.TRACKING_GAINS)},
              "rows": rows, "seconds": time.perf_counter() - t0}
    atomic_write_json(args.json, result, indent=2)
    for r in rows:
        s = r["impact_speed"]
        print(f"+-{r['half_range_deg']:g} deg (demo angle std {r['demo_angle_std_deg']:.1f}): cost / demos "
              f"fits {r['over_demo_cost']['demo_fits']:.2f}, ProMP samples {r['over_demo_cost']['promp_samples']:.2f}; "
              f"distance std demos {r['demo_distance']['std']:.3f}, samples {r['distance']['promp_samples']['std']:.3f} m; "
              f"impact-speed std fits {s['demo_fits']['speed']['std']:.3f}, samples {s['promp_samples']['speed']['std']:.3f}, "
              f"remainder {s['promp_samples']['remainder']['std']:.3f} m/s")
    return result


if __name__ == "__main__":
    main()
