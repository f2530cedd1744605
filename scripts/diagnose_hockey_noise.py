#!/usr/bin/env python
"""How much each of the hockey demonstrator's noise sources spreads its shots.

The demonstrator (``promp_gym/tasks/hockey/demonstrator.py``) has three noise sources: the aim
angle (``angle_noise_std``), the relative impact speed (``speed_noise_std``) and the key
postures (``posture_noise_std``).  This script shoots ``--shots`` straight shots at the goal
(0 degrees, 1.5 m) with each source alone at its default, then with all three, the env's reset
noise off (``reset_noise_scale=0``) and reset seeds ``--seed + i``, and reports the standard
deviation of the resting angle and distance.  The numbers are quoted in the demonstrator's
module docstring.

Usage::

    OMP_NUM_THREADS=1 python scripts/diagnose_hockey_noise.py --json OUT [--shots 100] [--seed 70000]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from promp_gym.demonstrations import collect_demonstrations  # noqa: E402
from promp_gym.files import atomic_write_json  # noqa: E402

ENV_ID = "promp_gym/Hockey-v0"
GOAL = (0.0, 1.5)
DEFAULTS = {"angle_noise_std": 1.0, "speed_noise_std": 0.02, "posture_noise_std": 0.005}
SOURCES = {"aim": ("angle_noise_std",), "speed": ("speed_noise_std",), "posture": ("posture_noise_std",),
           "all": tuple(DEFAULTS)}


def spread(source: str, shots: int, seed: int) -> dict:
    """Resting-angle and distance statistics of ``shots`` shots with only ``source``'s noise on."""
    kwargs = {k: (v if k in SOURCES[source] else 0.0) for k, v in DEFAULTS.items()}
    demos = collect_demonstrations(ENV_ID, n=shots, seed=seed, env_kwargs={"goal": GOAL, "reset_noise_scale": 0.0},
                                   demonstrator_kwargs=kwargs)
    angle = np.array([ep["infos"]["rest_angle"] for ep in demos])
    distance = np.array([ep["infos"]["rest_distance"] for ep in demos])
    return {"demonstrator_kwargs": kwargs, "angle_std_deg": float(angle.std(ddof=1)),
            "distance_std_m": float(distance.std(ddof=1)), "angle_mean_deg": float(angle.mean()),
            "distance_mean_m": float(distance.mean()), "success_rate": float(demos.success_rate())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="output file")
    ap.add_argument("--shots", type=int, default=100, help="shots per noise source (100)")
    ap.add_argument("--seed", type=int, default=70_000, help="first reset seed (70000)")
    args = ap.parse_args(argv)
    if args.shots < 2:
        ap.error(f"--shots must be at least 2, got {args.shots}")
    t0 = time.perf_counter()
    out = {"env_id": ENV_ID, "goal": list(GOAL), "shots": args.shots, "seed": args.seed,
           "sources": {s: spread(s, args.shots, args.seed) for s in SOURCES}}
    out["seconds"] = time.perf_counter() - t0
    for s, r in out["sources"].items():
        print(f"{s:8s} angle std {r['angle_std_deg']:.2f} deg, distance std {r['distance_std_m']:.3f} m, "
              f"success {100 * r['success_rate']:.0f} %")
    atomic_write_json(args.json, out, indent=2)
    print(f"-> {args.json} ({out['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
