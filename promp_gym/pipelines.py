"""The pipelines behind ``promp-gym fit`` and ``promp-gym train``, callable from Python.

* :func:`fit_task`: demonstrations -> ProMP (model-based) or state-action ProMPs (model-free,
  mixture) with the task's ``fit`` settings -> evaluated policy with its provenance.
* :func:`train_task`: the same imitation policy, then episodic weight-space refinement
  (:func:`promp_gym.rl.refine`, thesis Sec. 5.2) -> evaluated refined policy.
* :func:`recorded_command`: the canonical ``promp-gym`` command a policy file records, so that
  every shipped file names the command that regenerates it.

:mod:`promp_gym.cli` parses the command line and calls these; scripts and tests call them
directly.
"""
from __future__ import annotations

import functools
import json
import shlex

import numpy as np

import promp_gym  # noqa: F401  (registers the environments)
from .core.checks import count, seed as check_seed
from .tasks import TASKS

__all__ = ["fit_task", "train_task", "check_trainable", "check_demonstration_files", "fit_primitive",
           "merge_demonstrations", "build_model_free_policy", "recorded_command", "fit_command", "train_command",
           "train_budget", "demonstrator_kwargs_of"]


def _one_blas_thread(fn):
    """Run ``fn`` with the BLAS and LAPACK libraries on one thread (``threadpoolctl``).

    A multi-threaded BLAS splits matrix products and eigendecompositions differently for each
    thread count, and the last bits of a fit follow it: measured, ``promp-gym fit BoxPushing-v1``
    moved its covariances by up to 6.5e-11 and its mean return by 2.3e-9 between
    ``OMP_NUM_THREADS=1`` and 2 (default on a 2-core machine).  On one thread ``fit`` and ``train``
    write the same file on any number of cores, so the shipped policies regenerate byte for byte
    on any machine of the same CPU kind (OpenBLAS chooses its kernels by CPU, so other CPUs can
    still differ in the last bits; the tests compare regenerated files to 1e-9).  The fits are small
    (a few hundred weights): ``fit_task`` of BoxPushing-v1 took 7.4-8.5 s on one thread against
    7.4-8.2 s on two, ViaPoint-v0 0.9-1.0 s against 0.9 s (two repeats each, 2-core machine).
    """
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        import scipy.linalg  # noqa: F401  (loads scipy's own BLAS, so that the limit covers it too)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper


def demonstrator_kwargs_of(metadata: dict) -> dict:
    """The demonstrator arguments a policy was trained from, by its provenance metadata: ``training``'s
    ``demonstrator_kwargs`` (``promp-gym train``), or those its ``demonstration_sets`` share (``fit`` of the
    model-free tasks); ``{}`` (the demonstrator's defaults) when neither says, and a ``ValueError`` when
    the sets used different ones (then no single demonstrator stands for them)."""
    training = metadata.get("training", {}) if isinstance(metadata, dict) else {}
    if "demonstrator_kwargs" in training:
        return dict(training["demonstrator_kwargs"] or {})
    kws = [dict(s.get("demonstrator_kwargs") or {}) for s in training.get("demonstration_sets", [])]
    if kws and any(k != kws[0] for k in kws):
        raise ValueError(f"the policy's demonstration sets used different demonstrator arguments {kws}")
    return kws[0] if kws else {}


def _check_fittable(env_id: str, spec: dict) -> None:
    """Tasks without ``fit`` settings in TASKS (goal-conditioned Hockey-v0) have no shipped policy to build."""
    if "fit" not in spec:
        raise ValueError(f"{env_id} has no 'fit' settings in promp_gym.tasks.TASKS and no shipped policy "
                         "(promp_gym/Hockey-v0: its experiments are scripts/bench_hockey.py, its figure "
                         "promp-gym plot promp_gym/Hockey-v0, its refinement promp-gym train promp_gym/Hockey-v0)")


#: evaluation episodes of fit and train are seeded apart from the demonstrations' seeds (``seed + i``)
EVAL_SEED_OFFSET = 10_000_000


def _evaluate_and_record(policy, training: dict, eval_episodes: int, seed: int, extra: dict | None = None,
                         row_keys=()) -> dict:
    """Measure ``policy`` on ``eval_episodes`` episodes seeded ``EVAL_SEED_OFFSET + seed`` and make its
    metadata the provenance ``training`` followed by that measurement (the keys every policy file
    of fit and train has, then the row's ``row_keys`` and ``extra``, in that order, so that the same
    command writes the same file).  The evaluation runs with ``training`` already in place: the
    row reads how the policy came about.  :return: the evaluation row."""
    from .evaluation import evaluate

    policy.metadata = {"training": training}
    row = evaluate(policy, n_episodes=eval_episodes, seed=EVAL_SEED_OFFSET + seed)
    policy.metadata = {
        "training": training,
        "success_rate": row["success_rate"], "success_ci95": row["ci95"], "eval_episodes": row["episodes"],
        "eval_seed": EVAL_SEED_OFFSET + seed, "mean_return": row["mean_return"],
        **{k: row.get(k) for k in row_keys}, **(extra or {}),
        "promp_gym_version": promp_gym.__version__,
    }
    return row


#: ``promp-gym fit`` options of ``fit_task``'s fit-setting overrides
_FIT_FLAGS = {"n_basis": "--n-basis", "width_factor": "--width-factor", "regularization": "--regularization",
              "alpha": "--alpha"}
#: the default of ``--eval-episodes`` (fit and train), left out of a recorded command
_EVAL_EPISODES = 100


def recorded_command(verb: str, env_id: str, options) -> str:
    """The ``promp-gym`` command line a policy file records as its ``command``.

    ``options`` are ``(flag, value)`` pairs in the order written; a None value (the task's
    default was used) is left out, a list gives the flag once per element.  The command is
    canonical, not the line typed: the full task ID, options in one order, ``--out`` and
    options that do not change the file (``--no-progress``, ``--n-envs 1``) left out, so the
    same run records the same command however it was spelt.
    """
    parts = ["promp-gym", verb, env_id]
    for flag, value in options:
        for v in (value if isinstance(value, (list, tuple)) else [] if value is None else [value]):
            parts += [flag, str(v)]
    return shlex.join(parts)


def train_command(env_id, algorithm, episodes, seed, eval_episodes, n_envs: int = 1) -> str:
    """The ``promp-gym train`` command of a run (algorithm and budget resolved to the task's defaults).
    ``--n-envs`` is written when it is not 1: the refinement's provenance in the file records it (and
    PPO's rollouts depend on it), so the same file needs it."""
    return recorded_command("train", env_id, [
        ("--algo", algorithm), ("--episodes", episodes), ("--seed", seed),
        ("--eval-episodes", None if eval_episodes == _EVAL_EPISODES else eval_episodes),
        ("--n-envs", None if n_envs == 1 else n_envs)])


def fit_command(env_id, demos, seed, n_demos, eval_episodes, overrides):
    """``fit_task``'s call as the ``promp-gym fit`` command that makes the same file, or None when
    it has none: demonstrations passed in memory, or a fit setting the command line cannot set."""
    if demos is not None and not (isinstance(demos, str) or
                                  (isinstance(demos, (list, tuple)) and all(isinstance(d, str) for d in demos))):
        return None
    given = {k: v for k, v in overrides.items() if v is not None}
    if set(given) - set(_FIT_FLAGS):
        return None
    return recorded_command("fit", env_id, [
        ("--demos", [demos] if isinstance(demos, str) else demos), ("--seed", seed), ("--n-demos", n_demos),
        *((_FIT_FLAGS[k], given.get(k)) for k in _FIT_FLAGS),
        ("--eval-episodes", None if eval_episodes == _EVAL_EPISODES else eval_episodes)])


@_one_blas_thread
def fit_task(env_id: str, demos=None, out: str | None = None, eval_episodes: int = 100, seed: int | None = None,
             n_demos: int | None = None, command: str | None = None, **overrides):
    """Demonstrations -> ProMP -> policy, evaluated and saved with its provenance.

    The task's ``fit`` settings choose the kind: ``"model_based"`` (default; a ProMP fitted with
    ``ProMP.fit``), ``"model_free"`` (one :class:`~promp_gym.control.model_free.ModelFreeProMP`
    on the task's demonstration set) or ``"mixture"`` (one model-free primitive per named
    demonstration set, run by :class:`~promp_gym.control.mixture.PrimitiveMixture`).

    :param demos: a :class:`~promp_gym.demonstrations.DemonstrationSet` or a file; for the
        model-free kinds also a list of them, one per primitive (default: record the task's sets).
    :param command: the ``command`` the provenance records (``promp-gym fit`` passes its own, with
        the files it loaded); None: the ``promp-gym fit`` command equivalent to this call
        (:func:`recorded_command`), or None when the call has none (demonstrations in memory, a fit
        setting without a command-line option): the ``fit`` settings and demonstrations are recorded
        either way.
    :return: ``(policy, evaluation row)``.
    """
    spec = TASKS[env_id]
    _check_fittable(env_id, spec)
    # checked before anything runs or is recorded (seed=1.7 ran as 1 and recorded --seed 1.7, which the
    # command line refuses; eval_episodes=0 failed after the fit)
    seed = check_seed(seed, allow_none=True)
    n_demos = None if n_demos is None else count("n_demos", n_demos)
    eval_episodes = count("eval_episodes", eval_episodes)
    if n_demos is not None and demos is not None:
        raise ValueError(f"n_demos (--n-demos {n_demos}): the demonstrations are the ones given (--demos); "
                         "record a set of that size with promp-gym demos --n, or leave n_demos out")
    if command is None:
        command = fit_command(env_id, demos, seed, n_demos, eval_episodes, overrides)
    kind = spec.get("fit", {}).get("kind", "model_based")
    if kind in ("model_free", "mixture"):
        return _fit_model_free(env_id, kind, demos, out, eval_episodes, seed, n_demos, command, **overrides)
    if kind != "model_based":
        raise ValueError(f"TASKS[{env_id!r}]['fit']['kind'] must be model_based, model_free or mixture, got {kind!r}")
    from .demonstrations import DemonstrationSet, collect_demonstrations
    from .policy import ProMPPolicy

    fit_cfg = dict(spec.get("fit", {}))
    fit_cfg.pop("kind", None)
    n_demos = int(n_demos if n_demos is not None else fit_cfg.pop("n_demos", 50))
    fit_cfg.pop("n_demos", None)
    seed = int(seed if seed is not None else fit_cfg.pop("seed", 0))
    fit_cfg.pop("seed", None)
    fit_cfg.update({k: v for k, v in overrides.items() if v is not None})
    if isinstance(demos, (list, tuple)):
        if len(demos) != 1:
            raise ValueError(f"demos: {env_id} fits one ProMP from one demonstration set, got {len(demos)}")
        demos = demos[0]
    if demos is None:
        demos = collect_demonstrations(env_id, n=n_demos, seed=seed)
    elif isinstance(demos, str):
        demos = DemonstrationSet.load(demos)
    if demos.env_id != env_id:
        raise ValueError(f"the demonstrations are of {demos.env_id!r}, not {env_id!r}")
    if fit_cfg.get("alpha") is not None and len(demos) > 1:
        # the fit would not use it (Eq. 2.14 has the sample covariance), yet the record would say it did
        raise ValueError(f"alpha (--alpha) is the prior covariance of a fit from a single demonstration (thesis "
                         f"footnote 2); these {len(demos)} demonstrations have a sample covariance (Eq. 2.14): "
                         "leave alpha out")
    promp = promp_gym.ProMP.fit(demos, **fit_cfg)
    ctrl = dict(spec.get("controller", {}))
    policy = ProMPPolicy(promp, env_id, env_kwargs=demos.metadata.get("env_kwargs", {}), seed=seed, **ctrl)
    training = {"method": "imitation", "demonstrations": len(demos), "demo_seed": demos.metadata.get("seed"),
                "demonstrator": demos.metadata.get("demonstrator"), "fit": fit_cfg, "command": command}
    if demos.metadata.get("demonstrator_kwargs"):   # another demonstrator than the task's (absent otherwise)
        training["demonstrator_kwargs"] = demos.metadata["demonstrator_kwargs"]
    if "selected" in demos.metadata:   # a subset of a recorded set (DemonstrationSet indexing)
        training["demo_selected"] = demos.metadata["selected"]
    row = _evaluate_and_record(policy, training, eval_episodes, seed, extra={"demo_success_rate": demos.success_rate()})
    if out:
        policy.save(out)
    return policy, row


#: arguments of ModelFreeProMP.fit that a task's ``fit`` settings may hold
_MODEL_FREE_FIT_ARGS = ("n_basis", "control_basis", "sensor_basis", "width_factor", "ridge", "prior_scale",
                        "prior_dof", "velocity")


def fit_primitive(demos, env_id: str, **fit_kwargs):
    """A :class:`~promp_gym.control.model_free.ModelFreeProMP` of one demonstration set.

    The sensor channels (``env.sensor_from_observation``) are modelled when the task has any
    (``sensor_dim > 0``); ``fit_kwargs`` are those of ``ModelFreeProMP.fit``.
    """
    import gymnasium as gym

    from .control.model_free import ModelFreeProMP

    unknown = sorted(set(fit_kwargs) - set(_MODEL_FREE_FIT_ARGS))
    if unknown:
        raise ValueError(f"fit settings {unknown} are not arguments of ModelFreeProMP.fit {_MODEL_FREE_FIT_ARGS}")
    recorded_for = getattr(demos, "env_id", None)
    if recorded_for is not None and recorded_for != env_id:
        # (quad-link demonstrations fitted as BoxPushing-v1 got an empty force channel)
        raise ValueError(f"the demonstrations are of {recorded_for!r}, not {env_id!r}")
    base = gym.make(env_id).unwrapped
    try:
        sensors = base.sensor_from_observation if getattr(base, "sensor_dim", 0) else None
    finally:
        base.close()
    return ModelFreeProMP.fit(demos, sensors=sensors, **fit_kwargs)


def merge_demonstrations(sets) -> "promp_gym.DemonstrationSet":
    """One :class:`~promp_gym.demonstrations.DemonstrationSet` holding the episodes of ``sets`` in order."""
    from .demonstrations import DemonstrationSet

    sets = list(sets)
    if not sets or any(s.env_id != sets[0].env_id for s in sets):
        raise ValueError("sets must be a non-empty list of demonstration sets of one task")
    episodes = [ep for s in sets for ep in s.episodes]
    meta = {"merged": [{k: s.metadata.get(k) for k in ("set_name", "seed", "env_kwargs", "demonstrator_kwargs")}
                       for s in sets]}
    return DemonstrationSet(episodes, sets[0].env_id, sets[0].dt, sets[0].n_dof, meta)


def build_model_free_policy(env_id: str, demos=None, seed: int | None = None, **overrides):
    """The model-free policy of a task's ``fit`` settings, not yet evaluated.

    :param demos: None (record the task's sets named in ``fit["primitives"]``), or one
        :class:`~promp_gym.demonstrations.DemonstrationSet` (or file) per primitive.
    :param overrides: fit settings replacing the task's (e.g. ``n_basis``).
    :return: ``(policy, demonstration sets, fit settings used, seed)``.
    """
    from .demonstrations import DemonstrationSet, collect_demonstration_sets
    from .policy import ProMPPolicy

    spec = TASKS[env_id]
    cfg = dict(spec["fit"])
    kind = cfg.pop("kind")
    if kind not in ("model_free", "mixture"):
        raise ValueError(f"{env_id} is not a model-free task (fit kind {kind!r})")
    names = list(cfg.pop("primitives"))
    seed = check_seed(seed, allow_none=True)   # (int() recorded the demonstrations of seed 1.5 with seed 1)
    seed = int(seed if seed is not None else cfg.pop("seed", 0))
    cfg.pop("seed", None)
    eval_env_kwargs = dict(cfg.pop("eval_env_kwargs", {}))
    if overrides.get("regularization") is not None:
        raise ValueError("regularization (ridge/jerk) applies to model-based ProMPs; the model-free fit is a "
                         "ridge regression per channel (fit setting 'ridge')")
    cfg.update({k: v for k, v in overrides.items() if v is not None and k != "regularization"})
    if kind == "model_free" and len(names) != 1:
        raise ValueError(f"TASKS[{env_id!r}]['fit']: kind 'model_free' needs one demonstration set, got {names}")
    if demos is None:
        recorded = collect_demonstration_sets(env_id, names, seed=seed)
        sets = [recorded[n] for n in names]
    else:
        sets = list(demos) if isinstance(demos, (list, tuple)) else [demos]
        sets = [DemonstrationSet.load(d) if isinstance(d, str) else d for d in sets]
        if len(sets) != len(names):
            raise ValueError(f"demos: {env_id} fits {len(names)} primitive(s) ({', '.join(names)}), one set each; "
                             f"got {len(sets)}")
        for d in sets:
            if d.env_id != env_id:
                raise ValueError(f"the demonstrations are of {d.env_id!r}, not {env_id!r}")
    prims = [fit_primitive(d, env_id, **cfg) for d in sets]
    ctrl = dict(spec.get("controller", {}))
    promp = prims[0] if kind == "model_free" else prims
    policy = ProMPPolicy(promp, env_id, controller=kind, env_kwargs=eval_env_kwargs, seed=seed, **ctrl)
    policy.metadata = {"training": {
        "method": "imitation", "demonstrations": int(sum(len(d) for d in sets)),
        "demonstration_sets": [{"name": n, "episodes": len(d), "seed": d.metadata.get("seed"),
                                "env_kwargs": d.metadata.get("env_kwargs"),
                                "demonstrator_kwargs": d.metadata.get("demonstrator_kwargs"),
                                "demo_success_rate": d.success_rate()} for n, d in zip(names, sets)],
        # given sets carry their own seeds (demonstration_sets); seed recorded them only when none were given
        "demo_seed": seed if demos is None else None, "demonstrator": sets[0].metadata.get("demonstrator"),
        "fit": cfg}}
    return policy, sets, cfg, seed


def check_demonstration_files(env_id: str, paths) -> list:
    """``promp-gym fit TASK --demos ...`` of a model-free task regenerates the task's policy, whose
    provenance names the task's sets: the loaded sets, or a ``ValueError`` unless each file was
    recorded with the arguments of the set it stands for (``promp-gym demos TASK --set NAME``
    records one).  Python callers may fit a primitive to any set (:func:`build_model_free_policy`;
    the provenance records each set's own arguments)."""
    from .demonstrations import DemonstrationSet

    spec = TASKS[env_id]
    names = list(spec["fit"]["primitives"])
    task_sets = spec.get("demonstration_sets", {})
    sets = [DemonstrationSet.load(path) for path in paths]
    for name, path, d in zip(names, paths, sets):
        if d.env_id != env_id:
            raise ValueError(f"--demos {path}: the demonstrations are of {d.env_id!r}, not {env_id!r}")
        want = {k: json.loads(json.dumps(task_sets.get(name, {}).get(k) or {}))
                for k in ("env_kwargs", "demonstrator_kwargs")}
        got = {k: json.loads(json.dumps(d.metadata.get(k) or {})) for k in want}
        if got != want:
            raise ValueError(f"--demos {path}: recorded with {got}, the task's set {name!r} with {want}; record it "
                             f"with promp-gym demos {env_id} --set {name}")
    return sets


def _fit_model_free(env_id, kind, demos, out, eval_episodes, seed, n_demos, command, **overrides):
    if n_demos is not None:
        raise ValueError(f"n_demos: {env_id} uses its named demonstration sets ({', '.join(TASKS[env_id]['fit']['primitives'])}); "
                         "change TASKS or pass demos")
    policy, _, _, seed = build_model_free_policy(env_id, demos, seed, **overrides)
    policy.metadata["training"]["command"] = command
    row = _evaluate_and_record(policy, policy.metadata["training"], eval_episodes, seed,
                               row_keys=("correction_fraction",))
    if out:
        policy.save(out)
    return policy, row


@_one_blas_thread
def train_task(env_id: str, algorithm: str | None = None, episodes: int | None = None, seed: int = 0,
               n_envs: int = 1, out: str | None = None, out_dir: str | None = None, resume: bool = False,
               eval_episodes: int = 100, progress: bool = True, demonstrator_kwargs: dict | None = None,
               refine_kwargs: dict | None = None):
    """Demonstrations -> ProMP -> refinement by RL -> evaluation, with the task's ``train`` settings.

    ``TASKS[env_id]["train"]`` makes the task harder than the one demonstrated in one of two ways:
    ``demonstrator_kwargs`` (an imperfect demonstrator, e.g. ViaPoint-v0's ``bias``) and
    ``env_kwargs`` (the task the imitation policy is refined and evaluated on differs from the one
    the demonstrations were recorded on, e.g. a moved via-point).  Model-based tasks fit a ProMP to
    ``fit["n_demos"]`` demonstrations recorded with ``seed``; model-free tasks (``fit["kind"] ==
    "model_free"``) fit their one primitive to their demonstration set recorded with ``seed``
    (:func:`build_model_free_policy`); a mixture (``"mixture"``, box pushing) fits one primitive per
    set and is refined as one vector, its primitives' weights stacked.  Goal-conditioned tasks
    (``train["kind"] == "contextual"``, Hockey-v0) build their contextual policy with the function
    ``train["policy"]`` names (``module:function``, called with ``seed`` and ``context_features``; it
    records its own demonstrations) and refine it with ``"contextual_reps"``; the rows are evaluated
    on that policy's task (its ``env_kwargs``).

    :param refine_kwargs: arguments of :func:`promp_gym.rl.refine` replacing the task's (e.g. a smaller
        ``batch_size`` or ``eval_episodes`` for a quick run); they are recorded in the provenance.
    :return: ``(refined policy, imitation row, refined row, refine result)``.
    """
    from .demonstrations import collect_demonstrations
    from .evaluation import evaluate
    from .policy import ProMPPolicy
    from .rl import refine

    spec = TASKS[env_id]
    cfg = dict(spec.get("train", {}))
    check_trainable(env_id, algorithm)
    if cfg.get("kind") == "contextual":
        return _train_contextual(env_id, cfg, algorithm, episodes, seed, n_envs, out, out_dir, resume, eval_episodes,
                                 progress, demonstrator_kwargs, refine_kwargs)
    kind = spec.get("fit", {}).get("kind", "model_based")
    algorithm, episodes = train_budget(cfg, algorithm, episodes)
    demo_kwargs = dict(cfg.get("demonstrator_kwargs", {}) if demonstrator_kwargs is None else demonstrator_kwargs)
    if kind == "model_based":
        n_demos = int(spec.get("fit", {}).get("n_demos", 50))
        demos = collect_demonstrations(env_id, n=n_demos, seed=seed, demonstrator_kwargs=demo_kwargs)
        n_recorded, demonstrator = len(demos), demos.metadata.get("demonstrator")
        imitation, before = fit_task(env_id, demos=demos, eval_episodes=eval_episodes, seed=seed)
    else:
        if demo_kwargs:
            raise ValueError(f"demonstrator_kwargs: {env_id} records its named demonstration set with the "
                             f"arguments in TASKS (got {demo_kwargs!r})")
        imitation, sets, _, _ = build_model_free_policy(env_id, seed=seed)
        n_recorded, demonstrator = sum(len(d) for d in sets), sets[0].metadata.get("demonstrator")
    task_kwargs = dict(cfg.get("env_kwargs", {}))
    if task_kwargs or kind != "model_based":
        imitation = ProMPPolicy(imitation.promp, env_id, controller=imitation.controller_name,
                                env_kwargs={**imitation.env_kwargs, **task_kwargs}, seed=seed,
                                metadata=imitation.metadata, **imitation.controller_kwargs)
        before = evaluate(imitation, n_episodes=eval_episodes, seed=EVAL_SEED_OFFSET + seed)
    opt_kwargs = dict(cfg.get("optimizer_kwargs", {}).get(algorithm, {}))
    batch = cfg.get("batch_size", {}).get(algorithm)
    result = refine(imitation, env_id, algorithm=algorithm, episodes=episodes, n_envs=n_envs, seed=seed,
                    out_dir=out_dir, resume=resume, progress=progress,
                    **{"optimizer_kwargs": opt_kwargs, "batch_size": batch, "n_components": cfg.get("n_components"),
                       **(refine_kwargs or {})})
    # model-free tasks: the demonstrator's arguments are those of their named set (the plot's fresh
    # demonstrations read them there, demonstrator_kwargs_of)
    training = {"demonstrations": n_recorded, "demo_seed": seed, "demonstrator": demonstrator,
                **({"demonstrator_kwargs": demo_kwargs} if kind == "model_based" else
                   {"demonstration_sets": imitation.metadata["training"]["demonstration_sets"]}),
                "fit": imitation.metadata["training"]["fit"],
                **({"task_env_kwargs": task_kwargs} if task_kwargs else {})}
    # a call with settings the command line cannot give has no command (the record holds them)
    has_command = not refine_kwargs and demo_kwargs == dict(cfg.get("demonstrator_kwargs", {}))
    return _finish_training(env_id, algorithm, episodes, seed, training, before, result, eval_episodes, out,
                            has_command)


def check_trainable(env_id: str, algorithm: str | None = None) -> None:
    """A ``ValueError`` now, before any work, if ``promp-gym train`` cannot refine this task with
    ``algorithm`` (None: the task's): a task without fit settings, a goal-conditioned task with another
    algorithm than ``"contextual_reps"``, or ``"contextual_reps"`` for a task without a context."""
    spec = TASKS[env_id]
    cfg = spec.get("train", {})
    if cfg.get("kind") == "contextual":
        algorithm = algorithm or cfg.get("algorithm", "contextual_reps")
        if algorithm != "contextual_reps":
            raise ValueError(f"{env_id} has a contextual policy (goal-conditioned task): --algo must be "
                             f"contextual_reps, got {algorithm!r}")
        return
    _check_fittable(env_id, spec)
    if algorithm == "contextual_reps":
        raise ValueError(f"algorithm 'contextual_reps' refines a contextual policy (a goal-conditioned task such as "
                         f"promp_gym/Hockey-v0); {env_id} has none: use power, reps, cmaes or ppo")


def train_budget(cfg: dict, algorithm, episodes):
    """The algorithm and the budget of a ``train`` run (the task's defaults when None), checked."""
    algorithm = algorithm or cfg.get("algorithm", "power")
    if episodes is None:
        episodes = cfg.get("episodes", 1000)
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer (or None for the task's budget), got {episodes!r}")
    return algorithm, int(episodes)


def _train_contextual(env_id, cfg, algorithm, episodes, seed, n_envs, out, out_dir, resume, eval_episodes, progress,
                      demonstrator_kwargs, refine_kwargs):
    """``train_task`` of a goal-conditioned task: its contextual policy refined by contextual REPS."""
    import importlib

    from .evaluation import evaluate
    from .rl import refine

    if demonstrator_kwargs:
        raise ValueError(f"demonstrator_kwargs: {env_id}'s policy builder records its demonstration set with the "
                         f"arguments in TASKS (got {demonstrator_kwargs!r})")
    algorithm, episodes = train_budget(cfg, algorithm, episodes)
    module, func = cfg["policy"].split(":")
    imitation, _ = getattr(importlib.import_module(module), func)(seed=seed, context_features=cfg["context_features"])
    before = evaluate(imitation, n_episodes=eval_episodes, seed=EVAL_SEED_OFFSET + seed)
    kwargs = {"batch_size": cfg.get("batch_size", {}).get(algorithm), "eval_every": cfg.get("eval_every", 5),
              "n_components": cfg.get("n_components"), "initial_std": cfg.get("initial_std"),
              "optimizer_kwargs": dict(cfg.get("optimizer_kwargs", {}).get(algorithm, {})), **(refine_kwargs or {})}
    result = refine(imitation, env_id, algorithm=algorithm, episodes=episodes, n_envs=n_envs, seed=seed,
                    out_dir=out_dir, resume=resume, progress=progress, **kwargs)
    training = {"policy": cfg["policy"], "demo_seed": seed, "demonstrations": imitation.metadata.get("demonstrations"),
                "context_features": imitation.context_features}
    return _finish_training(env_id, algorithm, episodes, seed, training, before, result, eval_episodes, out,
                            has_command=not refine_kwargs)


def _finish_training(env_id, algorithm, episodes, seed, training, before, result, eval_episodes, out, has_command):
    """Both ``train`` paths' end: evaluate the refined policy, record its provenance (``training``: how
    the imitation policy came about, and the ``promp-gym train`` command that makes the same file,
    None when ``has_command`` is false: a Python call with ``refine_kwargs`` or another demonstrator),
    save it.  :return: ``(policy, before, after, result)``."""
    policy = result.policy
    command = (train_command(env_id, algorithm, episodes, seed, eval_episodes,
                             int(result.provenance.get("n_envs", 1))) if has_command else None)
    record = {"method": "imitation+rl", **training,
              # wall time stays out of the file so that the same command rewrites it byte for byte
              "refinement": {k: v for k, v in result.provenance.items() if k != "wall_time_s"},
              "imitation_success_rate": before["success_rate"], "command": command}
    after = _evaluate_and_record(policy, record, eval_episodes, seed)
    if out:
        policy.save(out)
    return policy, before, after, result
