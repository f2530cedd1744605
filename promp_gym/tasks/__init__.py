"""One folder per thesis task.  ``TASKS`` is the registry: adding a task is one entry.

Each entry names the environment's entry point, its demonstrator factory
``make_demonstrator(env, **kwargs) -> object with act(obs, t)``, and the settings
``promp-gym fit`` uses for the shipped policy (``fit``: demonstrations, seed, and the
arguments of ``ProMP.fit``; ``controller``: arguments of the controller) and the
defaults of ``promp-gym train`` (``train``: demonstrator arguments, algorithm, budget).

Model-free tasks (Ch. 3) name their demonstration sets (``demonstration_sets``: episodes,
env and demonstrator arguments; recorded by
:func:`~promp_gym.demonstrations.collect_demonstration_sets`) and set ``fit["kind"]`` to
``"model_free"`` (one :class:`~promp_gym.control.model_free.ModelFreeProMP` of the one set in
``fit["primitives"]``) or ``"mixture"`` (one primitive per named set, run by
:class:`~promp_gym.control.mixture.PrimitiveMixture`); the other ``fit`` entries are arguments
of ``ModelFreeProMP.fit``, ``controller`` those of the controller.

ViaPoint-v0 uses 40 Gaussians of width factor 1.5 and ridge regression, the setting of the
ProMP rows of ``scripts/bench_via_point.py``: on demonstration seeds the benchmark does not
use it cost 1.06 x optimal (30 of width 2.0: 1.13 x) and its 1000 rollouts stay within a
std ratio of 0.91-1.04 of the ProMP (``tests/control/test_model_based.py``).
"""

def _pd_gains(inertia, omega):
    """Correction gains ``K_P = omega^2 M``, ``K_D = 2 omega M`` (lists) for a joint-space inertia ``M``."""
    return ([[round(omega ** 2 * m, 4) for m in row] for row in inertia],
            [[round(2 * omega * m, 4) for m in row] for row in inertia])


# Joint-space inertia of the quad-link arm (kg m^2, mj_fullM) in the middle of each task's movement:
# box pushing at t = 0.8 s of the reference push, the via-point task at t = 0.5 s of the mean
# demonstration.  Matrix gains make the correction PD of Eq. 3.23 critically damped at `omega` in
# every mode; diagonal gains of the same bandwidth per joint destabilise the arm's light modes
# (its inertia has eigenvalues down to 0.06 kg m^2 against diagonal entries of 0.3-17).
_BOX_PUSHING_INERTIA = [[8.59, 6.1, 3.9, 1.01], [6.1, 6.97, 3.41, 0.58], [3.9, 3.41, 2.21, 0.6],
                        [1.01, 0.58, 0.6, 0.34]]
_QUAD_LINK_INERTIA = [[14.04, 8.48, 3.09, 0.2], [8.48, 6.28, 3.11, 0.52], [3.09, 3.11, 2.29, 0.64],
                      [0.2, 0.52, 0.64, 0.34]]
BOX_PUSHING_KP, BOX_PUSHING_KD = _pd_gains(_BOX_PUSHING_INERTIA, 20.0)
QUAD_LINK_KP, QUAD_LINK_KD = _pd_gains(_QUAD_LINK_INERTIA, 40.0)

TASKS = {
    "promp_gym/ViaPoint-v0": {
        "entry_point": "promp_gym.tasks.via_point.env:ViaPointEnv",
        "demonstrator": "promp_gym.tasks.via_point.demonstrator:make_demonstrator",
        "fit": {"n_demos": 200, "seed": 0, "n_basis": 40, "width_factor": 1.5, "regularization": "ridge"},
        "controller": {"regularization": [1e-5, 1e-3], "discretization": "exact"},
        # `promp-gym train`: imperfect demonstrations (the demonstrator aims 0.1 above every
        # via-point; its imitation meets the 0.1 tolerance in about 40% of episodes), refined
        # PoWER without rollout reuse and with a slower covariance adaptation (c = 0.2) on
        # batches of 20: rollouts of earlier batches ran on other noise seeds, so the best of
        # them are mostly lucky ones and reusing them stalls the search.  Pilot on
        # demonstration seed 0 only (the benchmark uses seeds 1-5), 1000 episodes: the
        # defaults (reuse, c = 0.5, batch 10) ended at 76% success; this setting reached 95%
        # after 100 episodes and ended at 99%.  REPS and CMA-ES use their defaults.
        "train": {"demonstrator_kwargs": {"bias": 0.1}, "algorithm": "power", "episodes": 1000,
                  "batch_size": {"power": 20},
                  "optimizer_kwargs": {"power": {"reuse": False, "cov_learning_rate": 0.2}}},
        # the thesis's own figure that `promp-gym evaluate` prints next to the measured one
        "thesis": {"quantity": "cost/optimal", "value": 1.135, "format": "ratio", "source": "Table 2.2, ridge",
                   "fit": {"regularization": "ridge"},
                   "measure": "promp_gym.tasks.via_point.demonstrator:cost_over_optimal"},
    },
    # Thesis Sec. 3.4.2-3.4.3.  The box position is an env argument (or reset option), so the
    # three demonstrated sets of Sec. 3.4.2 are three calls of collect_demonstrations with the
    # env_kwargs of "demonstration_sets"; the heavy-box set of Sec. 3.4.3 uses the demonstrator's
    # pressing mode: a slow approach to the box, then a push of about 15 N whose level and time
    # course vary per demonstration, so that forces and torques vary together (force
    # conditioning needs that; a pusher that just tracks its reference pushes with the
    # torque limits, about -180 N, or, compliant, folds the arm into the table).
    "promp_gym/BoxPushing-v1": {
        "entry_point": "promp_gym.tasks.box_pushing.env:BoxPushingEnv",
        "demonstrator": "promp_gym.tasks.box_pushing.demonstrator:make_demonstrator",
        "demonstration_sets": {
            "box_2m": {"n_demos": 20, "env_kwargs": {"box_position": 2.0}},
            "box_3m": {"n_demos": 20, "env_kwargs": {"box_position": 3.0}},
            "no_box": {"n_demos": 20, "env_kwargs": {"no_box": True}},
            "heavy_box": {"n_demos": 20, "env_kwargs": {"box_position": 2.0, "box_mass": 1000.0},
                          "demonstrator_kwargs": {"gain": 10.0, "push_force": 15.0}},
        },
        # `promp-gym fit`: one model-free primitive per set of Sec. 3.4.2 (sets k = 0, 1, 2 recorded
        # with seeds 1000 k + i), run as a mixture of primitives; evaluated on the env's default
        # (box uniform in [2, 3] m, not observed).  Settings and their pilot: scripts/bench_box_pushing.py.
        "fit": {"kind": "mixture", "primitives": ["box_2m", "box_3m", "no_box"], "seed": 0, "n_basis": 30,
                "velocity": "analytic"},
        "controller": {"regularization": [1e-6, 1e-4, 1.0], "offset_std": 0.0, "n_offsets": 1,
                       "kp": BOX_PUSHING_KP, "kd": BOX_PUSHING_KD},
        # `promp-gym train`: the mixture refined for a box it was not shown, 4 kg instead of the
        # demonstrated 1 kg (the imitation policy succeeds in 89% of 100 episodes with 3 kg, 47% with
        # 4, 1% with 5; demonstration seed 0, evaluate seed 123; every failure pushes the box past its
        # target, by 5 cm on average), its three primitives' weights stacked, in the 57 principal
        # directions of their block-diagonal covariance (20 demonstrations per primitive: rank 19
        # each).  The env's reward hardly ranks pushes by success (a 5-cm miss of the box costs 0.025
        # against a tracking and effort cost of about 150, leaving the push path costs only through
        # the timed tracking term), so the box and path weights are 1e5 (a 5-cm error of either
        # costs 250).  Three pilots (scripts/pilot_train.py BoxPushing-v1: demonstration seed 0, the
        # shipped policy; refinement seed 1, 1000 episodes, each optimiser with its defaults, success
        # on 100 episodes, imitation 47%):
        # * the env's weights: CMA-ES in the 57 directions reached 98-100% within 300 episodes and
        #   lost it again (63% after 1000) while the return rose; REPS there fell to 0%;
        # * box weight 1e5 alone: REPS in the 57 directions 100% on the pilot, but measured on
        #   demonstration seeds 100000-500000 (scripts/results/train_box_pushing/box_weight_only/)
        #   41/45/15/53/47% -> 80/18/80/0/92%: the refined pushes put the box within 1-2 mm and left
        #   the push path by 6-7 cm, which the success test bounds and that return did not;
        # * box and path weights 1e5 (these settings): in the 57 directions CMA-ES 100% (its mean
        #   moved 22.2 whitened units), REPS 99% (18.2), PoWER 75% (6.9); in all 900 whitened
        #   weights CMA-ES 100% (62.3), REPS 98% (116.7), PoWER 97% (33.4).
        # REPS in the 57 directions stays the default: within one point of the best, its curve at
        # 98-100% from the second evaluation on (CMA-ES's dipped to 88%), moving less far, searching
        # only where the demonstrations varied.  Measured on seeds 600000-1000000 (README).
        "train": {"env_kwargs": {"box_mass": 4.0, "box_weight": 1e5, "path_weight": 1e5}, "algorithm": "reps",
                  "episodes": 1000, "n_components": 57},
    },
    # Thesis Sec. 3.4.4: 30 demonstrations (IK, minimum-jerk joint splines, inverse-dynamics tracking),
    # with half the demonstrator's default posture spread: a Gaussian over joint trajectories
    # fitted to the default 0.3-rad set puts only 55-65% of its own samples within 5 cm of both
    # via-points, to the 0.15-rad set 99.6% (pilot with 1 N m torque noise, scripts/bench_box_pushing.py;
    # on seed 0 with the shipped 5 N m: 46.6% and 98.0%); "wide" is the
    # default spread, measured there as well.  Both with torque noise 5 N m instead of the
    # demonstrator's default 1: the controller's gains are the demonstrations' state-action
    # regression, which learns feedback only when the demonstrations deviate and get corrected
    # (pilot, sets 1-2, 50 episodes each: correction dominant 12% of the time with 1 N m, 5-6%
    # with 3, 2-3% with 5 at 98-100% success, 1-2% with 8 at 90-96% success; measured on v0,
    # whose end-effector reading was one physics substep stale).
    "promp_gym/QuadLinkViaPoint-v1": {
        "entry_point": "promp_gym.tasks.box_pushing.via_point_env:QuadLinkViaPointEnv",
        "demonstrator": "promp_gym.tasks.box_pushing.demonstrator:make_via_point_demonstrator",
        "demonstration_sets": {"default": {"n_demos": 30, "env_kwargs": {},
                                           "demonstrator_kwargs": {"posture_noise_std": 0.15, "torque_noise_std": 5.0}},
                               "wide": {"n_demos": 30, "env_kwargs": {}, "demonstrator_kwargs": {"torque_noise_std": 5.0}}},
        "fit": {"kind": "model_free", "primitives": ["default"], "seed": 0, "n_basis": 20, "velocity": "analytic"},
        "controller": {"kp": QUAD_LINK_KP, "kd": QUAD_LINK_KD},
        # `promp-gym train`: the demonstrated primitive refined for a task it was not shown, the second
        # via-point moved 6 cm up (the imitation policy meets both 5-cm tolerances in 9-25% of episodes
        # on demonstration seeds 0-5), with a via-point weight of 1e5 instead of the env's 100 so that
        # the return ranks the rollouts by their via-point errors (with 100 a 5-cm miss costs 0.25
        # against an effort of about 180).  The search is in the 29 principal directions of Sigma_w
        # (30 demonstrations: its rank; the other 131 carry the fit's 1e-6 prior).  Pilot
        # (scripts/pilot_train.py QuadLinkViaPoint-v1: demonstration seed 0, the shipped policy; refinement seed
        # 1, 1000 episodes, each optimiser with its defaults, success on 100 episodes, imitation 20%):
        # in the 29 directions CMA-ES 100% (its mean moved 24.6 whitened units), REPS 95% (11.8),
        # PoWER 42% (4.5); in all 160 whitened weights REPS 100% (32.9), CMA-ES 79% (32.6), PoWER 42%
        # (12.4) (BLAS on one thread, as the script runs now; the first record, on the two-thread default,
        # had REPS 32.8 and PoWER 44% (13.4), the other runs identical); a draw from the demonstrations
        # lies about 5.4 units away in 29 directions.  CMA-ES
        # in the 29 directions is the default: the best success, searching only where the
        # demonstrations varied (though far along those directions).
        "train": {"env_kwargs": {"via_points": ((0.3, (2.0, -2.2)), (0.8, (2.6, -0.74))), "via_weight": 1e5},
                  "algorithm": "cmaes", "episodes": 1000, "n_components": 29},
        "thesis": {"quantity": "correction", "value": 0.01, "format": "percent", "source": "Sec. 3.4.4, approximate",
                   "measure": "promp_gym.evaluation:correction_fraction"},
    },
    # Thesis Sec. 2.5.5: two sets of ten scripted strikes (the stand-in for kinesthetic teaching),
    # "distance": straight shots at distances uniform in [1.0, 2.0] m; "angle": shots at angles
    # uniform in [-20, 20] degrees at 1.5 m.  The env's goal ranges make each set; the demonstrator
    # aims at the episode's desired goal with its noise (1 degree, 2 % speed).
    "promp_gym/Hockey-v0": {
        "entry_point": "promp_gym.tasks.hockey.env:HockeyEnv",
        "demonstrator": "promp_gym.tasks.hockey.demonstrator:make_demonstrator",
        "demonstration_sets": {
            "distance": {"n_demos": 10, "env_kwargs": {"goal_angle_range": (0.0, 0.0), "goal_distance_range": (1.0, 2.0)}},
            "angle": {"n_demos": 10, "env_kwargs": {"goal_angle_range": (-20.0, 20.0), "goal_distance_range": (1.5, 1.5)}},
        },
        # `promp-gym train` (and the defaults of scripts/bench_hockey_rl.py, whose docstring has the
        # pilot): the angle-conditioned ProMP (f) built by `policy` from the angle set, refined by
        # contextual episodic REPS on targets over the whole table, [-30, 30] degrees at 1.5 m, with
        # rbf context features, 8 principal directions, 40 episodes per update (two batches reused),
        # KL bound 0.5, initial search std 1.5 and MORE's entropy bound 0.99.
        "train": {"kind": "contextual", "policy": "promp_gym.experiments.hockey_rl:conditioned_policy",
                  "context_features": "rbf", "algorithm": "contextual_reps", "episodes": 2000,
                  "batch_size": {"contextual_reps": 40}, "eval_every": 10, "n_components": 8, "initial_std": 1.5,
                  "optimizer_kwargs": {"contextual_reps": {"epsilon": 0.5, "n_reuse": 2, "min_std": 1e-3,
                                                           "entropy_gamma": 0.99}}},
    },
}


def register_all() -> None:
    """Register every task with gymnasium (idempotent)."""
    import gymnasium as gym

    for env_id, spec in TASKS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=spec["entry_point"])
