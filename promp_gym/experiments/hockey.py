"""The robot-hockey experiments of Fig. 2.12 and Table 2.4 (thesis Sec. 2.5.5) on promp_gym/Hockey-v0.

Shared by ``scripts/bench_hockey.py`` (numbers, JSON; its docstring has the design decisions and
the measured results) and ``promp-gym plot promp_gym/Hockey-v0`` (the figure of the pucks'
resting positions).  :func:`run_experiments` records the task's two demonstration sets, fits
(b) the distance ProMP, (c) the angle ProMP, (d) the union ProMP, (e) their product
(``ProMP.product``, Eq. 2.24) and (f) the angle-conditioned ProMP (``ContextualProMP``, Eq. 2.23),
executes each with the model-based stochastic feedback controller (Sec. 2.4.4) on the env's
acceleration interface and returns resting positions and the costs of Table 2.4.

Execution (thesis Sec. 2.5.5: "The ProMPs provide at every time point the desired acceleration,
while the desired position is obtained from second-order Euler integration of the acceleration";
an inverse-dynamics controller tracks it).  The env's computed-torque loop integrates the
commanded accelerations into exactly that reference, so with ``feedback="reference"`` (default)
the stochastic controller closes its loop on the reference state: its plant is then exactly its
model, the joint-space double integrator, and the arm tracks the reference with the loop's PD.
The reference starts at a sample of the ProMP's start distribution (the arm at the env's reset
state; the PD pulls it on).  Three decisions, each a parameter, chosen on a pilot with the
demonstration sets of seed 1 (100 executions per row; ``scripts/bench_hockey.py`` has the numbers):

* ``feedback="reference"`` rather than the measured arm state (``"measured"``, the earlier
  default): on the measured state the controller also acts on the start's deviation from the
  ProMP's 10-sample start covariance and on the contact's deflection of the arm;
* ``covariance_target="closed_loop"`` (:class:`ModelBasedController`): the regularised gains
  reproduce only 0.6-0.9 of the ProMP's joint spread even on the exact model;
* ``tracking_gains`` (kp, kd) = (10000, 200) (critically damped at 100 rad/s) for the
  reproductions, while the demonstrations are recorded with the env's default (400, 40): the
  demonstrations are measured joint trajectories that include the arm's yield at the contact
  (kinesthetic teaching records the compliant arm); played back through the soft default loop
  the arm yields a second time and the angle primitive shoots 15 cm short (1.36 m, pilot),
  with (2500, 100) 5 cm short, with (10000, 200) on target (1.52 m).

Costs (the thesis does not give its cost functions, only what they penalise): the distance-set
cost penalises the angle's deviation from straight, ``(angle / 3 deg)^2``; the angle-set cost the
distance's deviation from 1.5 m, ``((d - 1.5 m) / 0.1 m)^2`` (both normalised by the env's success
tolerances); the combination cost is their sum.

Unscored shots (a decision, :func:`stats`).  A shot whose simulation blew up (the env resets the
data, ``info["sim_unstable"]``) or whose blade never moved the puck (``info["hit"]`` false) leaves
the puck at its start, angle 0 and distance 0, which the distance-set cost would score 0, the best
possible.  Such shots are left out of every cost and resting-angle/distance statistic and counted
instead: each row has ``unstable``, ``missed`` (stable shots without a hit), their sum
``unscored``, the indices ``unscored_shots`` and ``scored``; ``success_rate`` stays over all
shots (an unscored shot fails), and ``rest_positions`` keeps every shot (the figure draws them).

The context of (f) (a decision, ``context_features``).  Eq. 2.23 maps the task parameter ``s``
linearly to the mean weights, ``w | s ~ N(O s + o, Sigma_w)``, with ``{O, o}`` from ridge
regression and ``Sigma_w`` the covariance of the regression's residuals.  The angle set is a
curved family of strikes in joint space (turning the swing moves the joints nonlinearly, see
:func:`impact_speed_diagnosis`).  With ``s = a``, the target angle (``"linear"``, the thesis's
map), the conditioned means cut across that curve: their blade speed at the planned impact
(:func:`impact_speeds`) varies with the angle, U-shaped, by 0.06-0.11 m/s over the demonstrated
angles on the five measured demonstration seeds (0, 100000-400000), although the teacher swings
at one speed for 1.5 m; and the part of the demonstrations that is quadratic in ``a`` ends up in
``Sigma_w``.  The default takes the context vector ``s = [a, a^2]`` (``"quadratic"``,
:func:`promp_gym.policy.context_feature_vector`): the map stays linear in ``s`` and is fitted
the same way (Eq. 2.23 with that ``s``; the joint-Gaussian reading of Eq. 2.23 no longer
applies, the ridge regression does).  Its means' impact speeds vary by 0.01-0.08 m/s
(``OMP_NUM_THREADS=1 python scripts/diagnose_hockey_context_map.py --json
scripts/results/hockey_context/impact_speeds.json --seeds 0 100000 200000 300000 400000
500000``, 23 s).  Chosen on a pilot with the angle set of demonstration seed 500000 (which
shares no episode with the measured seeds), 60 target angles: the conditioned shots' distances
spread 0.063 m with the linear map (88 % success) and 0.044 m with the quadratic one (93 %; the
teacher's fresh shots spread 0.047 m), the conditioned means' 0.046 m and 0.025 m
(``scripts/results/hockey_context/pilot_seed500000_*.json``; the commands and the five measured
seeds' results are in the README).
"""
from __future__ import annotations

import mujoco
import numpy as np

from ..control.model_based import COVARIANCE_TARGETS, ModelBasedController
from ..core.checks import count
from ..core.checks import seed as check_seed
from ..core.promp import ContextualProMP, ProMP
from ..demonstrations import SET_SEED_STRIDE, collect_demonstration_sets, collect_demonstrations
from ..files import atomic_savefig
from ..policy import context_feature_vector
from ..tasks.hockey import scene
from ..tasks.hockey.demonstrator import IMPACT_TIME
from ..tasks.hockey.env import HockeyEnv

__all__ = ["CONTEXT_FEATURES", "run_experiments", "plot_resting_positions", "costs", "cost_ratio_interval",
           "execute", "PRIMITIVES", "N_BASIS", "REGULARIZATION", "FEEDBACK", "TRACKING_GAINS", "playback",
           "impact_speeds",
           "impact_speed_diagnosis", "own_fits", "fits_and_samples", "episode_rows", "stats", "scored_mask"]

#: the primitives of Fig. 2.12 (b)-(f), in the figure's order.
PRIMITIVES = ("distance", "angle", "union", "product", "conditioned")
#: Gaussian bases per joint (see scripts/bench_hockey.py for the pilot that chose 15 over the thesis' 10).
N_BASIS = 15
#: the controller's state regularisation (position, velocity variances; the controller's default),
#: see scripts/bench_hockey.py for the sweep that kept it.
REGULARIZATION = (1e-5, 1e-3)

ENV_ID = "promp_gym/Hockey-v0"
#: the context vectors of (f)'s map (Eq. 2.23) from the target angle ``a``: ``"quadratic"``
#: ``s = [a, a^2]`` (default) or the thesis's ``"linear"`` ``s = a`` (module docstring).
CONTEXT_FEATURES = ("quadratic", "linear")
#: how the controller closes its loop (see :func:`execute` and the module docstring).
FEEDBACK = ("reference", "measured")
#: (kp, kd) of the reproducing env's computed-torque loop (module docstring).
TRACKING_GAINS = (10000.0, 200.0)
#: reset-seed offset of the teacher's fresh shots (disjoint from the demonstrations' seeds).
TEACHER_SEED = 1_000_000
ANGLE_SCALE = 3.0        # degrees: the env's angle tolerance
DISTANCE_SCALE = 0.1     # m: the env's distance tolerance
ANGLE_SET_DISTANCE = 1.5


def costs(angle, distance) -> dict:
    """Per-shot costs of Table 2.4 (see the module docstring)."""
    angle, distance = np.asarray(angle, dtype=float), np.asarray(distance, dtype=float)
    # one value per shot (1-D) or a scalar: a column of angles against a row of distances broadcast to
    # every angle with every distance (a (3, 3) table whose std is not the shots')
    if angle.ndim > 1 or distance.ndim > 1 or (angle.ndim == distance.ndim == 1 and angle.shape != distance.shape):
        raise ValueError(f"angle and distance must have one value per shot (1-D arrays of one length, or a "
                         f"scalar), got shapes {angle.shape} and {distance.shape}")
    c_dist = (angle / ANGLE_SCALE) ** 2
    c_angle = ((distance - ANGLE_SET_DISTANCE) / DISTANCE_SCALE) ** 2
    return {"distance_cost": c_dist, "angle_cost": c_angle, "combination_cost": c_dist + c_angle}


def summary(angle, distance) -> dict:
    """Mean and std of each cost of Table 2.4, and the resting angles' and distances' statistics;
    all NaN for no shots (every shot of a row unscored, see :func:`stats`)."""
    angle, distance = np.asarray(angle, dtype=float), np.asarray(distance, dtype=float)
    if angle.size == 0:
        nan = float("nan")
        out = {k: {"mean": nan, "std": nan} for k in ("distance_cost", "angle_cost", "combination_cost")}
        out.update({k: {"mean": nan, "std": nan, "min": nan, "max": nan} for k in ("angle", "distance")})
        return out
    out = {}
    for k, v in costs(angle, distance).items():
        out[k] = {"mean": float(np.mean(v)), "std": float(np.std(v))}
    out["angle"] = {"mean": float(np.mean(angle)), "std": float(np.std(angle)), "min": float(np.min(angle)),
                    "max": float(np.max(angle))}
    out["distance"] = {"mean": float(np.mean(distance)), "std": float(np.std(distance)),
                       "min": float(np.min(distance)), "max": float(np.max(distance))}
    return out


def cost_ratio_interval(demo_costs, rep_costs, n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> list:
    """Bootstrap interval of ``mean(rep_costs) / mean(demo_costs)`` (percentile method).

    Both samples are resampled with replacement (the demonstrations and the executions are
    each a finite sample), so the interval shows how far the ratio of acceptance point 1 moves
    with the sampling alone.
    """
    d, r = np.asarray(demo_costs, dtype=float), np.asarray(rep_costs, dtype=float)
    if d.ndim != 1 or r.ndim != 1:
        raise ValueError(f"demo_costs and rep_costs must be 1-D samples of costs, got shapes {d.shape} and {r.shape}")
    if d.size < 2 or r.size < 2:
        raise ValueError(f"demo_costs and rep_costs need at least two values each, got {d.size} and {r.size}")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(r))):
        raise ValueError("demo_costs and rep_costs must be finite (leave unscored shots out, scored_mask)")
    if np.any(d < 0) or np.any(r < 0) or not d.sum() > 0:
        raise ValueError("costs must be >= 0 and the demonstrations' not all zero (their mean divides the ratio)")
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot!r}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    rng = np.random.default_rng(check_seed(seed))   # (True ran as seed 1, 1.5 failed in numpy unnamed)
    dm = d[rng.integers(0, d.size, (int(n_boot), d.size))].mean(axis=1)
    rm = r[rng.integers(0, r.size, (int(n_boot), r.size))].mean(axis=1)
    ratio = rm / dm
    return [float(np.quantile(ratio, (1 - level) / 2)), float(np.quantile(ratio, (1 + level) / 2))]


_HOCKEY_INTERFACE = ("dynamics_model", "set_reference_state", "reference_state", "horizon")


def _hockey_env(env):
    """``env`` itself when it has the Hockey-v0 env's reference-state interface that the experiments use
    (a HockeyEnv, or an object standing in for one), else the env under its gymnasium wrappers
    (``gym.make`` wraps it; the wrappers do not pass those methods on), or ``TypeError``."""
    if all(hasattr(env, name) for name in _HOCKEY_INTERFACE):
        return env
    base = getattr(env, "unwrapped", None)
    if base is not None and all(hasattr(base, name) for name in _HOCKEY_INTERFACE):
        return base
    raise TypeError(f"env must be a Hockey-v0 environment (HockeyEnv, wrapped or not), got "
                    f"{type(getattr(env, 'unwrapped', env)).__name__}")


def execute(env, promp, n, seed, goals=None, promp_for=None, regularization=REGULARIZATION,
            feedback: str = "reference", covariance_target: str = "closed_loop", reference_start: str = "promp",
            deterministic: bool = False):
    """``n`` executions; ``promp_for(goal)`` builds a per-episode ProMP (conditioning).

    ``feedback`` (module docstring): ``"reference"`` -- the controller acts on the reference the
    env's computed-torque loop tracks, started at a sample of the ProMP's start distribution;
    ``"measured"`` -- on the measured arm state.  ``reference_start="measured"`` leaves the
    reference at the arm's reset state instead (a pilot row).  Episode ``i`` is reset with seed ``10000 + i``;
    the controller's noise and the reference starts come from ``default_rng(seed)``.
    ``deterministic=True`` (a diagnosis) starts the reference at the mean of the ProMP's start
    distribution and switches the controller's noise off: what the primitive's mean shoots.
    """
    if feedback not in FEEDBACK:
        raise ValueError(f"feedback must be one of {FEEDBACK}, got {feedback!r}")
    if reference_start not in ("promp", "measured"):
        raise ValueError(f"reference_start must be 'promp' or 'measured', got {reference_start!r}")
    n = count("n", n)
    if goals is not None and len(goals) != n:
        raise ValueError(f"goals must hold one (angle, distance) goal per execution ({n}), got {len(goals)}")
    rng = np.random.default_rng(check_seed(seed))
    env = _hockey_env(env)

    def controller(p):
        return ModelBasedController(p, env.dynamics_model(), horizon=env.horizon, regularization=regularization,
                                    covariance_target=covariance_target)

    ctrl = None if promp_for is not None else controller(promp)
    rows = []
    for i in range(n):
        goal = None if goals is None else goals[i]
        obs, _ = env.reset(seed=10000 + i, options=None if goal is None else {"goal": goal})
        c = ctrl if promp_for is None else controller(promp_for(goal))
        if feedback == "reference" and reference_start == "promp":
            start_mean, start_cov = c.start_distribution()
            env.set_reference_state(start_mean if deterministic else rng.multivariate_normal(start_mean, start_cov))
        for t in range(env.horizon):
            y = env.reference_state() if feedback == "reference" else env.state_from_observation(obs)
            obs, _, term, _, info = env.step(c.act(y, t, rng, deterministic=deterministic))
            if term:
                break
        rows.append(_shot_row(info))
    return rows


def playback(env, promp, weights, seed_offset: int = 10000):
    """Shots of given ProMP weight vectors, played back open loop through the env's reference.

    Each ``weights[i]`` gives the trajectory ``q[k] = Psi(k / horizon) w``, ``k = 0..horizon``; the
    reference starts at ``q[0]`` and is driven by the accelerations of its finite differences at
    the env's step, so the reference *is* that trajectory (after step ``t`` the env's
    ``reference_state()`` holds ``q[t + 1]``, to rounding) and the arm tracks it with the env's PD
    (thesis Sec. 2.5.5: the desired position is the second-order Euler integral of the
    acceleration).  The env integrates velocity first (``q_ref += qd_ref dt`` with the new
    ``qd_ref``), so the velocities are ``v[k] = (q[k] - q[k-1]) / dt`` for ``k >= 1`` with
    ``v[0] = v[1]`` the reference's start velocity, and step ``t`` commands ``(v[t+1] - v[t]) / dt``.
    Reset seed ``seed_offset + i``; scored against the combination goal.  No stochastic
    controller: this separates what the representation shoots from what the controller adds.
    """
    env = _hockey_env(env)
    weights = np.asarray(weights, dtype=float)
    if weights.ndim != 2 or weights.shape[1] != promp.dim:
        raise ValueError(f"weights must be (n, {promp.dim}) weight vectors of the ProMP (one row per shot), got "
                         f"shape {weights.shape}")
    z = np.arange(env.horizon + 1) / env.horizon
    psi = promp.basis_matrix(z)[:, : promp.n_dof]
    rows = []
    for i, w in enumerate(weights):
        q = psi @ w
        qd = np.diff(q, axis=0) / env.dt
        qd = np.vstack([qd[:1], qd])          # qd[k] = (q[k] - q[k-1]) / dt, the start's velocity qd[0] = qd[1]
        env.reset(seed=seed_offset + i, options={"goal": (0.0, ANGLE_SET_DISTANCE)})
        env.set_reference_state(np.r_[q[0], qd[0]])
        for t in range(env.horizon):
            _, _, term, _, info = env.step((qd[t + 1] - qd[t]) / env.dt)
            if term:
                break
        rows.append(_shot_row(info))
    return rows


def impact_speeds(model, promp, weights, t_impact: float = IMPACT_TIME) -> np.ndarray:
    """Horizontal blade speed (m/s) at ``t_impact`` (s) of each weight vector's trajectory, by kinematics.

    ``v = J(q) q_dot`` of the site ``blade`` at the trajectory's posture and velocity
    ``Psi(z) w`` (``z = t_impact / duration``, the analytic velocity rows); no contact, no arm
    dynamics: what the joint trajectory itself says about the swing at the planned impact.
    """
    t_impact = float(t_impact)
    if not 0.0 <= t_impact <= promp.duration:
        raise ValueError(f"t_impact must lie in the movement, [0, {promp.duration}] s, got {t_impact!r}")
    w_all = np.atleast_2d(np.asarray(weights, dtype=float))
    if w_all.ndim != 2 or w_all.shape[1] != promp.weight_mean.size:
        raise ValueError(f"weights must be ({promp.weight_mean.size},) or (n, {promp.weight_mean.size}), "
                         f"got shape {np.shape(weights)}")
    psi = promp.basis_matrix(np.array([t_impact / promp.duration]))[0]
    n = promp.n_dof
    data = mujoco.MjData(model)
    out = []
    for w in w_all:
        y = psi @ w
        v = scene.blade_jacobian(model, y[:n], data)[:3] @ y[n:]
        out.append(float(np.hypot(v[0], v[1])))
    return np.array(out)


def impact_speed_diagnosis(model, promp, fits, samples, t_impact: float = IMPACT_TIME, eps: float = 1e-6,
                           distances: dict | None = None) -> dict:
    """How much of the blade's impact speed a Gaussian over the weights can reproduce.

    The resting distance follows the puck's launch speed, which follows the blade's speed at
    contact (``distances``, the played-back resting distances of ``"demo_fits"`` and
    ``"promp_samples"``, give the correlation of ``s`` with them; nan marks an unscored shot,
    left out).  That speed is a nonlinear
    function of the weights, ``s(w) = |J(q) q_dot|`` (:func:`impact_speeds`); split it into its
    first-order part at the ProMP mean, ``l(w) = s(mu) + g^T (w - mu)`` (``g`` by central
    differences of step ``eps``), and the remainder ``r = s - l``.  A Gaussian with the
    demonstrations' mean and covariance reproduces the spread of ``l`` (``sqrt(g^T Sigma g)``)
    but not the way ``r`` goes with it: the demonstrations lie on the curved family of swings
    their teacher makes, on which ``r`` cancels part of ``l`` (the teacher turns the swing without
    changing its speed), while the Gaussian's samples combine several swings' deviations and
    leave that family, so their ``r`` adds to ``l`` instead.  Rows for the demonstrations' own fits
    and for ``samples``: mean and std (ddof 1 for the fits) of ``s``, of ``l`` and of ``r``, and
    the correlation of ``l`` and ``r`` (nan for two or fewer rows); and ``s(mu)``.

    The measured rows are in ``scripts/bench_hockey.py``'s docstring.
    """
    mu = np.asarray(promp.weight_mean, dtype=float)
    s0 = float(impact_speeds(model, promp, mu, t_impact)[0])
    steps = np.eye(mu.size) * float(eps)
    grad = (impact_speeds(model, promp, mu + steps, t_impact) - impact_speeds(model, promp, mu - steps, t_impact)) / (2 * eps)
    out = {"t_impact": float(t_impact), "speed_at_mean": s0,
           "linear_std_of_promp": float(np.sqrt(grad @ promp.weight_cov @ grad))}
    for name, w, ddof in (("demo_fits", fits, 1), ("promp_samples", samples, 0)):
        w = np.atleast_2d(np.asarray(w, dtype=float))
        s = impact_speeds(model, promp, w, t_impact)
        lin = s0 + (w - mu) @ grad
        out[name] = {part: {"mean": float(np.mean(x)), "std": float(np.std(x, ddof=ddof))}
                     for part, x in (("speed", s), ("linear", lin), ("remainder", s - lin))}
        out[name]["corr_linear_remainder"] = float(np.corrcoef(lin, s - lin)[0, 1]) if len(w) > 2 else float("nan")
        if distances is not None and name in distances:
            d = np.asarray(distances[name], dtype=float)
            keep = np.isfinite(d)          # nan: an unscored shot (stats), whose distance says nothing
            out[name]["corr_speed_distance"] = (float(np.corrcoef(s[keep], d[keep])[0, 1]) if keep.sum() > 2
                                                else float("nan"))
        out[name]["n"] = int(len(w))
    return out


def own_fits(positions, **fit) -> np.ndarray:
    """Each demonstration's own basis fit: ``ProMP.fit`` of the demonstration twice, its
    least-squares weights, ``(n_demos, D)``."""
    return np.array([ProMP.fit([x, x], **fit).weight_mean for x in positions])


def fits_and_samples(env, promp, fits, samples) -> dict:
    """What the representation itself shoots: :func:`playback` of the demonstrations' own ``fits``
    and of ``samples`` of ``promp`` (rows ``"demo_fits"``, ``"promp_samples"``), with
    :func:`impact_speed_diagnosis` of both, correlated with their resting distances
    (``"impact_speed"``)."""
    rows = {"demo_fits": stats(playback(env, promp, fits)), "promp_samples": stats(playback(env, promp, samples))}
    dist = {key: np.where(scored_mask(r), [d for _, d in r["rest_positions"]], np.nan) for key, r in rows.items()}
    return {**rows, "impact_speed": impact_speed_diagnosis(env.model, promp, fits, samples, distances=dist)}


#: resting distance (m) above which a shot without a recorded ``hit`` flag counts as a hit (the
#: env's own threshold for ``info["hit"]``).
HIT_DISTANCE = 0.01


def _shot_row(info) -> dict:
    """One shot's outcome from its final-step ``info``; ``hit`` from ``info["hit"]`` (infos recorded
    before the env had the flag: resting distance above :data:`HIT_DISTANCE`)."""
    hit = info.get("hit")
    return {"angle": info["rest_angle"], "distance": info["rest_distance"], "is_success": bool(info["is_success"]),
            "n_torque_clipped": info["n_torque_clipped"], "sim_unstable": bool(info.get("sim_unstable", False)),
            "hit": bool(info["rest_distance"] > HIT_DISTANCE) if hit is None else bool(hit)}


def _is_scored(row) -> bool:
    return bool(row.get("hit", True)) and not bool(row["sim_unstable"])


def episode_rows(ds) -> list:
    """One shot row per recorded episode of a demonstration set."""
    return [_shot_row(ep["infos"]) for ep in ds.episodes]


def stats(rows) -> dict:
    """Summary of executions: costs, resting angles and distances, success, clipping.

    The costs and the resting angles' and distances' statistics are over the scored shots only:
    a shot whose simulation blew up (``unstable``) or whose blade missed the puck (``missed``)
    rests at angle 0, distance 0 and would score the best distance-set cost (module docstring,
    "Unscored shots"); ``unscored`` counts both and ``unscored_shots`` lists their indices.
    ``success_rate`` is over all ``episodes``; ``rest_positions`` holds every shot.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("rows must hold at least one execution (stats of no shots have no success rate)")
    keep = [i for i, r in enumerate(rows) if _is_scored(r)]
    unscored = [i for i, r in enumerate(rows) if not _is_scored(r)]
    a = np.array([rows[i]["angle"] for i in keep], dtype=float)
    d = np.array([rows[i]["distance"] for i in keep], dtype=float)
    out = summary(a, d)
    unstable = [bool(r["sim_unstable"]) for r in rows]
    out.update({"episodes": len(rows), "success_rate": float(np.mean([r["is_success"] for r in rows])),
                "torque_clipped_steps_mean": float(np.mean([r["n_torque_clipped"] for r in rows])),
                "unstable": int(sum(unstable)),
                "missed": int(sum(not u and not bool(r.get("hit", True)) for r, u in zip(rows, unstable))),
                "scored": len(keep), "unscored": len(unscored), "unscored_shots": unscored,
                "rest_positions": [[r["angle"], r["distance"]] for r in rows]})
    return out


def scored_mask(row) -> np.ndarray:
    """Which of a :func:`stats` row's ``rest_positions`` its costs score (bool, one per shot); rows
    written before ``unscored_shots`` existed score every shot."""
    mask = np.ones(len(row["rest_positions"]), dtype=bool)
    mask[np.asarray(row.get("unscored_shots", []), dtype=int)] = False
    return mask


def plot_resting_positions(result: dict, path: str) -> None:
    """Fig. 2.12 (b)-(f): the pucks' resting positions seen from above, one panel per primitive."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(PRIMITIVES)
    titles = ["(b) distance", "(c) angle", "(d) union", "(e) product (b)x(c)", "(f) conditioned on angle"]
    fig, axes = plt.subplots(1, 5, figsize=(17, 4), sharex=True, sharey=True)
    for ax, key, title in zip(axes, keys, titles):
        for name, colour in (("distance", "tab:blue"), ("angle", "tab:orange")):
            demo = np.array(result["demonstrations"][name]["rest_positions"])
            a = np.radians(demo[:, 0])
            ax.scatter(-demo[:, 1] * np.sin(a), demo[:, 1] * np.cos(a), s=14, marker="x", color=colour, alpha=0.5,
                       label=f"demos: {name}")
        rep = np.array(result["reproductions"][key]["rest_positions"])
        a = np.radians(rep[:, 0])
        ax.scatter(-rep[:, 1] * np.sin(a), rep[:, 1] * np.cos(a), s=10, color="k", label="executions")
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.set_xlabel("sideways displacement (m; left < 0)")
    axes[0].set_ylabel("forward displacement (m)")
    # below the panels: inside (b) the legend hid its shortest shots (a probe: 12 of 50 executions)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def run_experiments(seed: int = 0, episodes: int = 50, conditioned_episodes: int = 100,
                    n_basis: int = N_BASIS, regularization=REGULARIZATION, feedback: str = "reference",
                    covariance_target: str = "closed_loop", tracking_gains=TRACKING_GAINS,
                    teacher_episodes: int = 50, diagnose: bool = True, reference_start: str = "promp",
                    diagnosis_episodes: int = 200, conditioned_deterministic: bool = False,
                    context_features: str = "quadratic") -> dict:
    """Demonstrations, the five primitives and their executions (module docstring).

    Demonstration sets recorded with ``collect_demonstration_sets(..., seed=seed)``; execution
    ``i`` of each primitive reset with seed ``10000 + i``, the controller's noise from
    ``default_rng(seed)``; the target angles of (f) uniform in the demonstrated range from
    ``default_rng(seed + 1)``.  (b)-(e) are scored against the combination goal (straight, 1.5 m).
    ``regularization`` is the controller's (:class:`ModelBasedController`), (position, velocity);
    ``covariance_target`` too; ``feedback`` and ``reference_start`` see :func:`execute`; ``tracking_gains`` the
    ``(kp, kd)`` of the reproducing env's computed-torque loop (the demonstrations are recorded
    with the env's defaults).  ``teacher_episodes`` fresh shots of the demonstrator per set
    (reset seeds ``TEACHER_SEED + seed + 1000 k + i``, disjoint from the demonstrations'): what a
    perfect reproduction of the teacher would score (0 leaves them out).  ``diagnose``: also
    :func:`playback` each demonstration's own basis fit (``ProMP.fit`` of the demonstration
    twice: its least-squares weights), ``diagnosis_episodes`` samples of the set's ProMP, as many
    midpoints of random pairs of those fits and as many samples of a Gaussian with the fits'
    sample mean and covariance only (no prior; drawn in this order from
    ``default_rng([seed, 2, k])`` for set ``k``), as ``result["diagnosis"][set]``, with
    :func:`impact_speed_diagnosis` of the fits and the ProMP samples as its ``"impact_speed"``.
    ``conditioned_deterministic``: also execute (f)'s targets with ``deterministic=True``
    (:func:`execute`) as ``reproductions["conditioned_deterministic"]``: the conditioned means.
    ``context_features``: the context of (f)'s map (Eq. 2.23), :data:`CONTEXT_FEATURES`.
    """
    check_seed(seed)   # (before any recording: a float would be truncated for the demonstrations, refused later)
    if context_features not in CONTEXT_FEATURES:
        raise ValueError(f"context_features must be one of {CONTEXT_FEATURES}, got {context_features!r}")
    if feedback not in FEEDBACK:
        raise ValueError(f"feedback must be one of {FEEDBACK}, got {feedback!r}")
    if reference_start not in ("promp", "measured"):
        raise ValueError(f"reference_start must be 'promp' or 'measured', got {reference_start!r}")
    if covariance_target not in COVARIANCE_TARGETS:
        raise ValueError(f"covariance_target must be one of {COVARIANCE_TARGETS}, got {covariance_target!r}")
    try:
        gains = tuple(float(v) for v in tracking_gains)
    except (TypeError, ValueError):
        gains = ()
    if len(gains) != 2 or not all(np.isfinite(gains)) or min(gains) < 0:
        raise ValueError(f"tracking_gains must be (kp, kd) >= 0, got {tracking_gains!r}")
    if isinstance(teacher_episodes, bool) or not isinstance(teacher_episodes, (int, np.integer)) or teacher_episodes < 0:
        raise ValueError(f"teacher_episodes must be a non-negative integer, got {teacher_episodes!r}")
    for name, val in (("episodes", episodes), ("conditioned_episodes", conditioned_episodes), ("n_basis", n_basis),
                      ("diagnosis_episodes", diagnosis_episodes)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
            raise ValueError(f"{name} must be a positive integer, got {val!r}")
    try:
        reg = tuple(float(v) for v in regularization)
    except (TypeError, ValueError):
        reg = ()
    if len(reg) != 2 or not all(np.isfinite(reg)) or min(reg) <= 0:
        raise ValueError(f"regularization must be (position, velocity) positive variances, got {regularization!r}")
    sets = collect_demonstration_sets(ENV_ID, seed=seed)
    demo_rows = {name: stats(episode_rows(ds)) for name, ds in sets.items()}
    teacher_rows = {}
    if teacher_episodes:
        from ..tasks import TASKS

        cfgs = TASKS[ENV_ID]["demonstration_sets"]
        for k, name in enumerate(cfgs):
            fresh = collect_demonstrations(ENV_ID, n=int(teacher_episodes), seed=TEACHER_SEED + int(seed) + SET_SEED_STRIDE * k,
                                           env_kwargs=cfgs[name].get("env_kwargs"),
                                           demonstrator_kwargs=cfgs[name].get("demonstrator_kwargs"))
            teacher_rows[name] = stats(episode_rows(fresh))
    fit = {"n_basis": int(n_basis), "dt": sets["distance"].dt}
    promps = {"distance": ProMP.fit(sets["distance"].positions(), **fit),
              "angle": ProMP.fit(sets["angle"].positions(), **fit),
              "union": ProMP.fit(sets["distance"].positions() + sets["angle"].positions(), **fit)}
    promps["product"] = ProMP.product([promps["distance"], promps["angle"]])
    contexts = np.array([[ep["infos"]["rest_angle"]] for ep in sets["angle"].episodes])
    contextual = ContextualProMP.fit(sets["angle"].positions(), context_feature_vector(contexts, context_features),
                                     **fit)

    def conditioned(goal):
        return contextual.promp(context_feature_vector([goal[0]], context_features))

    env = HockeyEnv(kp=gains[0], kd=gains[1])
    reps = {}
    run = {"regularization": reg, "feedback": feedback, "covariance_target": covariance_target,
           "reference_start": reference_start}
    combination_goal = [(0.0, ANGLE_SET_DISTANCE)] * int(episodes)
    for key in ("distance", "angle", "union", "product"):
        reps[key] = stats(execute(env, promps[key], int(episodes), seed, goals=combination_goal, **run))
    lo, hi = float(contexts.min()), float(contexts.max())
    targets = np.random.default_rng(seed + 1).uniform(lo, hi, int(conditioned_episodes))
    goals = [(float(a), ANGLE_SET_DISTANCE) for a in targets]
    reps["conditioned"] = stats(execute(env, None, int(conditioned_episodes), seed, goals=goals,
                                        promp_for=conditioned, **run))
    reps["conditioned"]["target_angles"] = targets.tolist()
    variants = ["conditioned"]
    if conditioned_deterministic:
        reps["conditioned_deterministic"] = stats(execute(env, None, int(conditioned_episodes), seed, goals=goals,
                                                          promp_for=conditioned,
                                                          deterministic=True, **run))
        reps["conditioned_deterministic"]["target_angles"] = targets.tolist()
        variants.append("conditioned_deterministic")
    for key in variants:
        keep = scored_mask(reps[key])
        errs = np.array([r[0] for r in reps[key]["rest_positions"]])[keep] - targets[keep]
        reps[key]["angle_error"] = ({"mean": float(errs.mean()), "std": float(errs.std()),
                                     "abs_max": float(np.abs(errs).max())} if errs.size
                                    else dict.fromkeys(("mean", "std", "abs_max"), float("nan")))
    diagnosis = {}
    if diagnose:
        # what the representation itself shoots (no controller): (i) each demonstration's own
        # basis fit played back, (ii) samples of the set's ProMP played back
        for k, name in enumerate(("distance", "angle")):
            rng = np.random.default_rng([int(seed), 2, k])
            own = own_fits(sets[name].positions(), **fit)
            m = int(diagnosis_episodes)
            samples = rng.multivariate_normal(promps[name].weight_mean, promps[name].weight_cov, m)
            pairs = [rng.choice(len(own), 2, replace=False) for _ in range(m)]
            empirical = rng.multivariate_normal(own.mean(axis=0), np.cov(own.T), m)
            diagnosis[name] = {**fits_and_samples(env, promps[name], own, samples),
                               "demo_midpoints": stats(playback(env, promps[name],
                                                                [(own[i] + own[j]) / 2 for i, j in pairs])),
                               "empirical_samples": stats(playback(env, promps[name], empirical))}
    env.close()
    settings = {"episodes": int(episodes), "conditioned_episodes": int(conditioned_episodes), "seed": int(seed),
                "fit": fit, "controller": "model_based", "regularization": list(reg), "feedback": feedback,
                "reference_start": reference_start, "covariance_target": covariance_target, "tracking_gains": list(gains),
                "teacher_episodes": int(teacher_episodes), "diagnose": bool(diagnose),
                "diagnosis_episodes": int(diagnosis_episodes), "conditioned_deterministic": bool(conditioned_deterministic),
                "context_features": context_features,
                "cost_scales": {"angle_deg": ANGLE_SCALE, "distance_m": DISTANCE_SCALE},
                "angle_set_distance": ANGLE_SET_DISTANCE, "conditioned_context_range": [lo, hi]}
    return {"env_id": ENV_ID, "settings": settings, "demonstrations": demo_rows, "teacher": teacher_rows,
            "reproductions": reps, "diagnosis": diagnosis}
