"""Refining the angle-conditioned hockey primitive by contextual episodic REPS (issue 5, point 5).

The thesis's outlook (Sec. 5.2) starts reinforcement learning from the imitation policy.  Here the
start is the angle-conditioned ProMP (f) of Fig. 2.12 (Sec. 2.5.5): ``ContextualProMP.fit`` of the
task's angle demonstration set (10 shots at angles uniform in [-20, 20] degrees, 1.5 m) with the
demonstrations' resting angles as the context (Eq. 2.23), run by the model-based stochastic feedback
controller (Sec. 2.4.4).  It is refined on targets over the whole marked table range,
:data:`TABLE_ANGLE_RANGE` = [-30, 30] degrees at 1.5 m: the scene draws its shooting lines from -30
to +30 degrees and the demonstrator is calibrated over that range, while the demonstrations cover
only [-20, 20] degrees (and a given seed's ten angles less than that).  Outside the demonstrated
angles the conditioned primitive still aims well (angle errors below 1 degree at +-30 degrees in a
pilot with demonstration seed 1) but shoots too far (1.6-2.2 m instead of 1.5 m): its linear context
map extrapolates the strike speed wrongly.  The distance error depends on the angle roughly
quadratically and asymmetrically, so the upper-level policy gets the features ``phi(s) = [s, s^2]``
(``context_features="quadratic"``; a correction linear in ``s`` cannot fix both ends), or the
localised features ``phi(s) = [s, b(s)]`` (``context_features="rbf"``: normalised Gaussian radial
bases with ``rbf_centres`` centres evenly over ``angle_range``, :mod:`promp_gym.policy`), so that a
correction at the edges of the table leaves the centre alone (the default here and in
``scripts/bench_hockey_rl.py``: 65 of 100 after 2000 episodes with rbf features and the entropy
bound, 58 with quadratic features and none; the global quadratic map traded the centre against
the edges).

Used by ``scripts/bench_hockey_rl.py`` (its docstring has the settings and the measured numbers) and
the tests.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.checks import count, seed as check_seed
from ..core.learning import nearest_spd
from ..core.promp import ContextualProMP
from ..demonstrations import collect_demonstration_sets
from ..policy import RBF_CENTRES, RBF_WIDTH, ProMPPolicy, n_context_features
from .hockey import ANGLE_SET_DISTANCE, ENV_ID, N_BASIS

__all__ = ["TABLE_ANGLE_RANGE", "conditioned_policy", "rl_env_kwargs"]

#: the whole table's range of shooting angles (degrees): the scene's marked shooting lines.
TABLE_ANGLE_RANGE = (-30.0, 30.0)


def rl_env_kwargs(angle_range=TABLE_ANGLE_RANGE, distance: float = ANGLE_SET_DISTANCE, **extra) -> dict:
    """Env arguments of the refinement: target angles uniform in ``angle_range``, distance fixed."""
    lo, hi = (float(v) for v in angle_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and -90.0 <= lo < hi <= 90.0):
        raise ValueError(f"angle_range must be (lo, hi) degrees with -90 <= lo < hi <= 90, got {angle_range!r}")
    taken = sorted({"goal_angle_range", "goal_distance_range"} & set(extra))
    if taken:   # they replaced angle_range and distance silently (the context features kept angle_range)
        raise ValueError(f"{', '.join(taken)}: set by angle_range and distance; pass those instead")
    return {"goal_angle_range": (lo, hi), "goal_distance_range": (float(distance), float(distance)), **extra}


def conditioned_policy(seed: int = 0, angle_range=TABLE_ANGLE_RANGE, distance: float = ANGLE_SET_DISTANCE,
                       context_features: str = "rbf", n_basis: int = N_BASIS, n_demos: int | None = None,
                       env_kwargs: dict | None = None, rbf_centres: int = RBF_CENTRES,
                       rbf_width: float = RBF_WIDTH) -> tuple[ProMPPolicy, dict]:
    """The angle-conditioned ProMP (f) as a contextual :class:`~promp_gym.policy.ProMPPolicy`.

    Demonstrations: the task's ``"angle"`` set recorded with
    ``collect_demonstration_sets(ENV_ID, names=["angle"], seed=seed)`` (the same set as in
    ``scripts/bench_hockey.py`` for that seed), the first ``n_demos`` of them if given.  The
    context is the desired goal's angle (``context_dims=(0,)``); with ``"quadratic"`` features the
    fitted linear map (Eq. 2.23) gets a zero column for ``s^2``, so the policy is exactly the
    conditioned ProMP of ``bench_hockey.py --context-features linear`` (the thesis's map; that
    script's default fits the ``s^2`` column too) until the refinement changes it; likewise ``"rbf"``
    gets zero columns for its ``rbf_centres`` radial bases (centres evenly over ``angle_range``,
    standard deviation ``rbf_width`` centre spacings).

    :return: ``(policy, info)``; ``info`` has the demonstrations' resting angles and distances.
    """
    seed = check_seed(seed)    # (1.5 ran as seed 1)
    sets = collect_demonstration_sets(ENV_ID, names=["angle"], seed=seed)
    ds = sets["angle"]
    if n_demos is not None:
        n_demos = count("n_demos", n_demos, minimum=2)   # (-3 sliced off the last three)
        if n_demos > len(ds):
            raise ValueError(f"n_demos must be at most the angle set's {len(ds)} demonstrations, got {n_demos}")
    episodes = ds.episodes if n_demos is None else ds.episodes[:n_demos]
    positions = ds.positions() if n_demos is None else ds.positions()[:n_demos]
    contexts = np.array([[ep["infos"]["rest_angle"]] for ep in episodes])
    fitted = ContextualProMP.fit(positions, contexts, n_basis=n_basis, dt=ds.dt)   # (int() ran 12.9 as 12)
    lo, hi = (float(v) for v in angle_range)
    params = ({"low": [lo], "high": [hi], "n_centres": rbf_centres, "width": rbf_width}
              if context_features == "rbf" else None)
    extra = n_context_features(1, context_features, params) - 1
    gain = np.hstack([fitted.gain, np.zeros((fitted.gain.shape[0], extra))])
    # projected as ContextualProMP's constructor did until it kept its input (the refinement's outcome
    # follows round-off: see promp_gym.rl.refine), so the documented runs reproduce
    promp = ContextualProMP(fitted.basis, fitted.n_dof, gain, fitted.offset, nearest_spd(fitted.weight_cov),
                            fitted.duration)
    kwargs = rl_env_kwargs(angle_range, distance, **(env_kwargs or {}))
    policy = ProMPPolicy(promp, ENV_ID, env_kwargs=kwargs, context_dims=(0,), context_features=context_features,
                         context_feature_params=params,
                         metadata={"demonstrations": {"set": "angle", "seed": int(seed), "n": len(episodes)}})
    info = {"demo_angles": contexts[:, 0].tolist(),
            "demo_distances": [float(ep["infos"]["rest_distance"]) for ep in episodes]}
    return policy, info
