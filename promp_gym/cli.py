"""``promp-gym demos | fit | train | evaluate | plot | render``.

* ``promp-gym demos TASK --n 200 --seed 0 --out demos.npz``: record demonstrations (``--set NAME``:
  one of the task's named sets, as ``fit`` records it).
* ``promp-gym fit TASK [--demos FILE]``: fit a ProMP with the task's settings, measure its
  success rate and write ``policies/<Task>-vN.npz`` (this regenerates the shipped policy);
  for the model-free tasks one primitive per demonstration set (``--demos`` once per set).
* ``promp-gym train TASK [--algo power|reps|cmaes|ppo] [--episodes N] [--seed S]``:
  demonstrations -> fit -> episodic RL refinement -> ``policies/<Task>-vN.refined.npz``;
  prints the evaluation row before and after refinement.
* ``promp-gym evaluate [TASK ...]``: one row per shipped policy.
* ``promp-gym plot TASK --out FILE.png``: Fig. 2.2-style distributions (Hockey-v0: Fig. 2.12,
  the pucks' resting positions under the distance, angle, union, product and conditioned ProMPs).
* ``promp-gym render TASK --out FILE.png``: the last frame of one episode of the shipped policy
  (``--policy FILE`` for another; tasks without a shipped policy, Hockey-v0: of the demonstrator).
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import shlex
import sys

import numpy as np

import promp_gym  # noqa: F401  (registers the environments)
from .files import atomic_imsave, atomic_write_json
from .tasks import TASKS

__all__ = ["main", "fit_task", "train_task", "check_trainable", "check_demonstration_files", "fit_primitive",
           "merge_demonstrations", "build_model_free_policy", "recorded_command"]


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


def _task(name: str) -> str:
    """The task ID of ``name``: a full ID, ``ViaPoint-v0`` or ``ViaPoint`` (with or without the
    ``promp_gym/`` prefix).  A task's name wins over a file of that name in the working folder."""
    if name in TASKS:
        return name
    short_name = name[len("promp_gym/"):] if name.startswith("promp_gym/") else name
    for env_id in TASKS:  # accept "ViaPoint-v0" and "ViaPoint"
        short = env_id.split("/", 1)[1]
        if short_name in (short, short.rsplit("-", 1)[0]):
            return env_id
    if name.endswith(".npz") or os.path.exists(name):
        raise ValueError(f"{name!r} is a file, not a task; give the task (one of {', '.join(TASKS)}) and the "
                         f"file with --policy (plot, render) or --policies FOLDER (evaluate)")
    base = short_name.rsplit("-v", 1)[0]
    for env_id in TASKS:  # another version of a known task (BoxPushing-v0 became v1)
        if env_id.split("/", 1)[1].rsplit("-v", 1)[0] == base:
            raise ValueError(f"unknown task {name!r}: this promp-gym has {env_id} (its env docstring's "
                             f"version history says what changed)")
    raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")


def _seed(text: str) -> int:
    """argparse type of ``--seed``: a non-negative integer (gymnasium refuses negative reset seeds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


def _writable(path: str, flag: str = "--out") -> None:
    """Fail now, before any work, if ``path`` cannot be written: its folder is created if missing
    (as the writers do) and must take a new file."""
    import tempfile

    if os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} is a folder; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    existing = folder
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise ValueError(f"{flag} {path!r} cannot be written: {existing!r} is a file, not a folder")
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except OSError as exc:
        raise ValueError(f"{flag} {path!r} cannot be written: its folder {folder!r} cannot hold a new file "
                         f"({exc.strerror or exc})") from None


def _file_format(path: str) -> str | None:
    """The ``format`` of a promp-gym npz file at ``path`` (policy or demonstrations), None for
    anything else (no file, another kind of file, unreadable)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return json.loads(str(f["metadata"])).get("format") if "metadata" in f.files else None
    except Exception:   # noqa: BLE001  (any unreadable file is "not ours")
        return None


def _not_another_kind(path: str, keeps: str, flag: str = "--out") -> None:
    """Refuse to write a file of kind ``keeps`` over a promp-gym file of the other kind (a policy
    over demonstrations or the reverse): that is a slip, not a replacement."""
    found = _file_format(path) if os.path.isfile(path) else None
    if found is not None and found != keeps:
        raise ValueError(f"{flag} {path} is a {found.replace('promp-gym-', '')} file; writing "
                         f"{keeps.replace('promp-gym-', '')} over it would destroy it: choose another path")


def _replacing_another_policy(path: str, given: bool, command: str) -> None:
    """Refuse to replace, at the *default* ``--out`` (``policies/``), a policy file that another
    command wrote: ``promp-gym fit TASK`` / ``train TASK`` regenerate the shipped files, but a
    run with other settings would silently put its policy where ``evaluate`` reads the shipped
    one.  An explicit ``--out`` (also the same path) is the user's choice."""
    if given or not os.path.isfile(path):
        return
    from .policy import ProMPPolicy

    try:
        recorded = (ProMPPolicy.read_metadata(path).get("training") or {}).get("command")
    except (ValueError, OSError):   # not a readable policy file: nothing of the user's is replaced
        return
    if recorded != command:
        raise ValueError(f"{path} holds the policy written by {recorded!r}; this run ({command}) would replace it "
                         f"with another: pass --out FILE (--out {path} replaces it on purpose)")


def _image_out(path: str, flag: str = "--out") -> None:
    """``path`` must name an image format matplotlib writes (by its extension) and be writable."""
    from matplotlib.figure import Figure

    formats = Figure().canvas.get_supported_filetypes()
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in formats:
        raise ValueError(f"{flag} {path!r}: the extension must be an image format, one of "
                         f"{', '.join(sorted(formats))}; got {('.' + ext) if ext else 'none'}")
    _writable(path, flag)


def _policy_path(env_id: str, folder: str = "policies") -> str:
    return os.path.join(folder, env_id.split("/", 1)[1] + ".npz")


def _policy_to_show(env_id: str, given: str | None) -> str:
    """The policy file ``plot``/``render`` read: ``given`` (``--policy``) or the shipped one, which must exist here."""
    from .evaluation import default_policies_dir

    if given is not None:
        return given
    name = os.path.basename(_policy_path(env_id))
    path = os.path.join(default_policies_dir(name), name)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no shipped policy {path!r} here or in the source checkout (run from the repository "
                                f"root or pass --policy)")
    return path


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
    options that do not change the file (``--n-envs``, ``--no-progress``) left out, so the
    same run records the same command however it was spelt.
    """
    parts = ["promp-gym", verb, env_id]
    for flag, value in options:
        for v in (value if isinstance(value, (list, tuple)) else [] if value is None else [value]):
            parts += [flag, str(v)]
    return shlex.join(parts)


def _train_command(env_id, algorithm, episodes, seed, eval_episodes) -> str:
    """The ``promp-gym train`` command of a run (algorithm and budget resolved to the task's defaults)."""
    return recorded_command("train", env_id, [
        ("--algo", algorithm), ("--episodes", episodes), ("--seed", seed),
        ("--eval-episodes", None if eval_episodes == _EVAL_EPISODES else eval_episodes)])


def _fit_command(env_id, demos, seed, n_demos, eval_episodes, overrides):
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
    if n_demos is not None and demos is not None:
        raise ValueError(f"n_demos (--n-demos {n_demos}): the demonstrations are the ones given (--demos); "
                         "record a set of that size with promp-gym demos --n, or leave n_demos out")
    if command is None:
        command = _fit_command(env_id, demos, seed, n_demos, eval_episodes, overrides)
    kind = spec.get("fit", {}).get("kind", "model_based")
    if kind in ("model_free", "mixture"):
        return _fit_model_free(env_id, kind, demos, out, eval_episodes, seed, n_demos, command, **overrides)
    if kind != "model_based":
        raise ValueError(f"TASKS[{env_id!r}]['fit']['kind'] must be model_based, model_free or mixture, got {kind!r}")
    from .demonstrations import DemonstrationSet, collect_demonstrations
    from .evaluation import evaluate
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
    policy.metadata = {"training": training}   # the evaluation row reads how the policy came about
    # evaluation episodes are seeded apart from the demonstrations' seeds
    row = evaluate(policy, n_episodes=eval_episodes, seed=10_000_000 + seed)
    policy.metadata = {
        "training": training,
        "success_rate": row["success_rate"], "success_ci95": row["ci95"], "eval_episodes": row["episodes"],
        "eval_seed": 10_000_000 + seed, "mean_return": row["mean_return"],
        "demo_success_rate": demos.success_rate(), "promp_gym_version": promp_gym.__version__,
    }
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
        want = {k: json.loads(json.dumps(task_sets.get(name, {}).get(k) or {}))
                for k in ("env_kwargs", "demonstrator_kwargs")}
        got = {k: json.loads(json.dumps(d.metadata.get(k) or {})) for k in want}
        if got != want:
            raise ValueError(f"--demos {path}: recorded with {got}, the task's set {name!r} with {want}; record it "
                             f"with promp-gym demos {env_id} --set {name}")
    return sets


def _fit_model_free(env_id, kind, demos, out, eval_episodes, seed, n_demos, command, **overrides):
    from .evaluation import evaluate

    if n_demos is not None:
        raise ValueError(f"n_demos: {env_id} uses its named demonstration sets ({', '.join(TASKS[env_id]['fit']['primitives'])}); "
                         "change TASKS or pass demos")
    policy, _, _, seed = build_model_free_policy(env_id, demos, seed, **overrides)
    policy.metadata["training"]["command"] = command
    row = evaluate(policy, n_episodes=eval_episodes, seed=10_000_000 + seed)
    policy.metadata.update({
        "success_rate": row["success_rate"], "success_ci95": row["ci95"], "eval_episodes": row["episodes"],
        "eval_seed": 10_000_000 + seed, "mean_return": row["mean_return"],
        "correction_fraction": row.get("correction_fraction"),
        "promp_gym_version": promp_gym.__version__,
    })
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
    algorithm, episodes = _train_budget(cfg, algorithm, episodes)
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
        before = evaluate(imitation, n_episodes=eval_episodes, seed=10_000_000 + seed)
    opt_kwargs = dict(cfg.get("optimizer_kwargs", {}).get(algorithm, {}))
    batch = cfg.get("batch_size", {}).get(algorithm)
    result = refine(imitation, env_id, algorithm=algorithm, episodes=episodes, n_envs=n_envs, seed=seed,
                    out_dir=out_dir, resume=resume, progress=progress,
                    **{"optimizer_kwargs": opt_kwargs, "batch_size": batch, "n_components": cfg.get("n_components"),
                       **(refine_kwargs or {})})
    # model-free tasks: the demonstrator's arguments are those of their named set (the plot's fresh
    # demonstrations read them there, promp_gym.cli.demonstrator_kwargs_of)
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


def _train_budget(cfg: dict, algorithm, episodes):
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
    algorithm, episodes = _train_budget(cfg, algorithm, episodes)
    module, func = cfg["policy"].split(":")
    imitation, _ = getattr(importlib.import_module(module), func)(seed=seed, context_features=cfg["context_features"])
    before = evaluate(imitation, n_episodes=eval_episodes, seed=10_000_000 + seed)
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
    from .evaluation import evaluate

    policy = result.policy
    command = _train_command(env_id, algorithm, episodes, seed, eval_episodes) if has_command else None
    record = {"method": "imitation+rl", **training,
              # wall time stays out of the file so that the same command rewrites it byte for byte
              "refinement": {k: v for k, v in result.provenance.items() if k != "wall_time_s"},
              "imitation_success_rate": before["success_rate"], "command": command}
    policy.metadata = {"training": record}   # the evaluation row reads how the policy came about
    after = evaluate(policy, n_episodes=eval_episodes, seed=10_000_000 + seed)
    policy.metadata = {
        "training": record,
        "success_rate": after["success_rate"], "success_ci95": after["ci95"], "eval_episodes": after["episodes"],
        "eval_seed": 10_000_000 + seed, "mean_return": after["mean_return"],
        "promp_gym_version": promp_gym.__version__,
    }
    if out:
        policy.save(out)
    return policy, before, after, result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="promp-gym", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("demos", help="record demonstrations of a task")
    p.add_argument("task")
    p.add_argument("--n", type=int, help="episodes (default 200; with --set: the set's size)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--set", help="one of the task's named demonstration sets (TASKS[task]['demonstration_sets']): "
                                 "its env and demonstrator arguments, and with --seed S the seeds fit uses for it "
                                 "(S + 1000 k for the k-th set)")
    p.add_argument("--out", required=True)

    p = sub.add_parser("fit", help="fit the task's ProMP policy and save it under policies/")
    p.add_argument("task")
    p.add_argument("--demos", action="append",
                   help="a demonstration file (default: record the task's sets); repeat it for a mixture, "
                        "one file per primitive in the order of the task's fit settings")
    p.add_argument("--out", help="policy file (default policies/<Task>-vN.npz)")
    p.add_argument("--seed", type=_seed)
    p.add_argument("--n-demos", type=int)
    p.add_argument("--n-basis", type=int)
    p.add_argument("--width-factor", type=float)
    p.add_argument("--regularization", choices=["ridge", "jerk"])
    p.add_argument("--alpha", type=float,
                   help="prior variance alpha*I of the weights, for a fit from a single demonstration (thesis "
                        "footnote 2; model-based tasks)")
    p.add_argument("--eval-episodes", type=int, default=100)

    p = sub.add_parser("train", help="imitation, then RL refinement in weight space; saves the refined policy")
    p.add_argument("task")
    p.add_argument("--algo", choices=["power", "reps", "cmaes", "ppo", "contextual_reps"],
                   help="default: the task's (contextual_reps for the goal-conditioned Hockey-v0)")
    p.add_argument("--episodes", type=int, help="training episodes (default: the task's; 1000 for the via-point tasks, "
                                                          "2000 for Hockey-v0)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--n-envs", type=int, default=1, help="worker processes for the rollouts")
    p.add_argument("--out", help="policy file (default policies/<Task>-vN.refined.npz)")
    p.add_argument("--out-dir", help="checkpoints and learning curve (default runs/<Task>-<algo>-<seed>)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out-dir")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", help="also write the two evaluation rows and the refinement's provenance as JSON")

    p = sub.add_parser("evaluate", help="success rate of every shipped policy")
    p.add_argument("tasks", nargs="*")
    p.add_argument("--policies", help="folder of policy files (default: policies/ here, else the source checkout's)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--json", help="also write the rows as JSON")

    p = sub.add_parser("plot", help="Fig. 2.2-style figure of demonstrations and reproductions")
    p.add_argument("task")
    p.add_argument("--out", required=True)
    p.add_argument("--policy", help="policy file (default: the shipped one)")
    p.add_argument("--n", type=int, default=None,
                   help="episodes of each distribution (default 200; Hockey-v0: executions of each primitive, default 50)")
    p.add_argument("--seed", type=_seed, default=0)

    p = sub.add_parser("render", help="save the last frame of one episode of the shipped policy "
                                      "(tasks without one: of the task's demonstrator)")
    p.add_argument("task")
    p.add_argument("--out", required=True)
    p.add_argument("--policy")
    p.add_argument("--seed", type=_seed, default=0)

    args = parser.parse_args(argv)
    try:
        return _run(args)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = (" (the last checkpoint is intact: the same command with --resume continues the run)"
                if args.cmd == "train" else "")
        print(f"interrupted{hint}", file=sys.stderr)
        return 130


def _run(args) -> int:
    from .demonstrations import collect_demonstrations
    from .evaluation import default_policies_dir, evaluate_shipped, format_table
    from .policy import ProMPPolicy

    if args.cmd == "demos":
        env_id = _task(args.task)
        _writable(args.out)
        _not_another_kind(args.out, "promp-gym-demonstrations")
        if args.set is not None:
            from .demonstrations import collect_demonstration_sets

            if args.n is not None:
                raise ValueError(f"--n: a named set has its own size (TASKS[{env_id!r}]['demonstration_sets'])")
            demos = collect_demonstration_sets(env_id, [args.set], seed=args.seed)[args.set]
        else:
            demos = collect_demonstrations(env_id, n=200 if args.n is None else args.n, seed=args.seed)
        demos.save(args.out)
        print(f"{len(demos)} demonstrations of {env_id} (seed {demos.metadata.get('seed', args.seed)}"
              f"{', set ' + args.set if args.set else ''}, demonstrator success "
              f"{100 * demos.success_rate():.1f}%) -> {args.out}")
        return 0
    if args.cmd == "fit":
        env_id = _task(args.task)
        if args.eval_episodes < 1:   # before the demonstrations are recorded
            raise ValueError(f"--eval-episodes must be a positive integer, got {args.eval_episodes}")
        out = args.out or _policy_path(env_id)
        _writable(out)
        if any(os.path.abspath(out) == os.path.abspath(d) for d in args.demos or []):
            raise ValueError(f"--out {out} is one of the --demos files; writing the policy over it would destroy the "
                             "demonstrations: choose another path")
        _not_another_kind(out, "promp-gym-policy")
        overrides = {"n_basis": args.n_basis, "width_factor": args.width_factor,
                     "regularization": args.regularization, "alpha": args.alpha}
        command = _fit_command(env_id, args.demos, args.seed, args.n_demos, args.eval_episodes, overrides)
        _replacing_another_policy(out, args.out is not None, command)
        demos = args.demos
        if demos and TASKS[env_id].get("fit", {}).get("kind") in ("model_free", "mixture"):
            demos = check_demonstration_files(env_id, demos)
        _, row = fit_task(env_id, demos=demos, out=out, eval_episodes=args.eval_episodes, seed=args.seed,
                          n_demos=args.n_demos, command=command, **overrides)
        print(format_table([row]))
        print(f"-> {out}")
        return 0
    if args.cmd == "train":
        env_id = _task(args.task)
        out = args.out or _policy_path(env_id).replace(".npz", ".refined.npz")
        algo = args.algo or TASKS[env_id].get("train", {}).get("algorithm", "power")
        out_dir = args.out_dir or os.path.join("runs", f"{env_id.split('/', 1)[1]}-{algo}-{args.seed}")
        check_trainable(env_id, args.algo)    # before any folder is made
        for flag, value in (("--episodes", args.episodes), ("--eval-episodes", args.eval_episodes),
                            ("--n-envs", args.n_envs)):
            if value is not None and value < 1:
                raise ValueError(f"{flag} must be a positive integer, got {value}")
        # the run's own files: a policy or JSON written over one of them would destroy it
        taken = {os.path.abspath(os.path.join(out_dir, f)): "a file of the run in --out-dir"
                 for f in ("checkpoint.npz", "curve.json", "curve.png")}
        for flag, path in (("--out", out), ("--json", args.json)):
            if not path:
                continue
            if os.path.abspath(path) in taken:
                raise ValueError(f"{flag} {path} would overwrite {taken[os.path.abspath(path)]}; choose another path")
            taken[os.path.abspath(path)] = "the policy file (--out)"
        _writable(out)
        _not_another_kind(out, "promp-gym-policy")
        _replacing_another_policy(out, args.out is not None, _train_command(
            env_id, *_train_budget(TASKS[env_id].get("train", {}), algo, args.episodes), args.seed,
            args.eval_episodes))
        _writable(os.path.join(out_dir, "curve.json"), "--out-dir")
        if args.json:
            _writable(args.json, "--json")
        has_checkpoint = os.path.exists(os.path.join(out_dir, "checkpoint.npz"))
        if args.resume and not has_checkpoint:
            print(f"--resume: no checkpoint in {out_dir}, starting a new run", file=sys.stderr)
        elif has_checkpoint and not args.resume:
            print(f"starting a new run in {out_dir}: its checkpoint and learning curve are replaced "
                  "(--resume continues that run)", file=sys.stderr)
        refined, before, after, result = train_task(
            env_id, algorithm=algo, episodes=args.episodes, seed=args.seed, n_envs=args.n_envs, out=out,
            out_dir=out_dir, resume=args.resume, eval_episodes=args.eval_episodes, progress=not args.no_progress)
        before["policy"], after["policy"] = "imitation", f"imitation + {algo}"
        print(format_table([before, after]))
        used, asked = result.provenance["episodes_used"], result.provenance["episodes"]
        rounded = f" ({asked} asked for, rounded up to whole batches of the optimiser)" if used > asked else ""
        print(f"refinement: {used} episodes{rounded}, "
              f"{result.provenance['unstable_rollouts']} unstable; curve in {out_dir}/curve.png")
        if args.json:
            atomic_write_json(args.json, {"command": refined.metadata["training"]["command"], "imitation": before,
                                          "refined": after, "refinement": result.provenance})
        print(f"-> {out}")
        return 0
    if args.cmd == "evaluate":
        tasks = [_task(t) for t in args.tasks] or None
        if args.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
        if args.json:
            _writable(args.json, "--json")
        unreadable: list = []
        folder = args.policies
        if folder is None:
            folder = default_policies_dir()
            if folder != "policies" and os.path.isdir(folder):
                print(f"(no policies/ here: the shipped policies of {folder})", file=sys.stderr)
        rows = evaluate_shipped(args.policies, tasks, n_episodes=args.episodes, seed=args.seed, errors=unreadable)
        for path, message in unreadable:
            print(f"error: skipped {path}: {message}", file=sys.stderr)
        if not rows:
            print(f"no {'readable ' if unreadable else ''}policies under {folder!r}", file=sys.stderr)
            return 1
        print(format_table(rows))
        if args.json:
            atomic_write_json(args.json, rows)
        return 1 if unreadable else 0
    if args.cmd == "plot":
        from .demonstrations import collect_demonstrations
        from .plotting import plot_distributions, rollout_observations

        env_id = _task(args.task)
        _image_out(args.out)
        if args.n is not None and args.n < 1:
            raise ValueError(f"--n must be a positive integer, got {args.n}")
        if env_id == "promp_gym/Hockey-v0":
            if args.policy is not None:
                raise ValueError("plot Hockey-v0 draws Fig. 2.12 from the five primitives it fits afresh; it takes no "
                                 "--policy (a refined contextual policy: promp-gym evaluate --policies FOLDER, or "
                                 "promp-gym render Hockey-v0 --policy FILE)")
            # Fig. 2.12: the pucks' resting positions under the five primitives (fitted here, no shipped policy)
            from .experiments.hockey import plot_resting_positions, run_experiments

            n = 50 if args.n is None else args.n
            plot_resting_positions(run_experiments(seed=args.seed, episodes=n, conditioned_episodes=n, teacher_episodes=0,
                                                   diagnose=False),
                                   args.out)
            print(f"-> {args.out}")
            return 0
        args.n = 200 if args.n is None else args.n
        policy = ProMPPolicy.load(_policy_to_show(env_id, args.policy), env=env_id)   # refuses another task's file
        # fresh demonstrations (seeds apart from the training ones) of the demonstrator the policy learned from
        demo_kwargs = demonstrator_kwargs_of(policy.metadata)
        demos = collect_demonstrations(env_id, n=args.n, seed=args.seed + 5_000_000, env_kwargs=policy.env_kwargs,
                                       demonstrator_kwargs=demo_kwargs)
        repro_obs = rollout_observations(policy, env_id, args.n, seed=args.seed + 6_000_000,
                                         env_kwargs=policy.env_kwargs)
        import gymnasium as gym
        base = gym.make(env_id, **policy.env_kwargs).unwrapped
        via_t, via_q = getattr(base, "via_times", None), getattr(base, "via_targets", None)
        demo_obs = np.array([ep["observations"] for ep in demos.episodes])
        demo_states, repro = base.state_from_observation(demo_obs), base.state_from_observation(repro_obs)
        task_space = sensors = None
        if hasattr(base, "ee_positions"):
            # the planar arms: a row of end-effector paths (Fig. 3.3, 3.5), task-space via-points on it
            task_space = (base.ee_positions(demo_states), base.ee_positions(repro))
        if getattr(base, "sensor_dim", 0):
            # box pushing's fingertip force (Fig. 3.4)
            sensors = (base.sensor_from_observation(demo_obs), base.sensor_from_observation(repro_obs),
                       getattr(base, "sensor_labels", [f"sensor {j + 1}" for j in range(base.sensor_dim)]))
        title = env_id + (f"  (demonstrator: {', '.join(f'{k}={v}' for k, v in demo_kwargs.items())})"
                          if demo_kwargs else "")
        if policy.env_kwargs:   # both rows run on the policy's task variant (e.g. a refined policy's moved via-point)
            title += f"  (task: {', '.join(f'{k}={v}' for k, v in policy.env_kwargs.items())})"
        plot_distributions(demo_states, repro, base.dt, args.out, via_t, via_q, title=title,
                           units=getattr(base, "state_units", ("rad", "rad/s")), task_space=task_space,
                           sensors=sensors)
        print(f"-> {args.out}")
        return 0
    if args.cmd == "render":
        import gymnasium as gym

        env_id = _task(args.task)
        _image_out(args.out)
        if args.policy is None and "fit" not in TASKS[env_id]:
            # no shipped policy (goal-conditioned Hockey-v0): show the task's demonstrator instead
            from .demonstrations import make_demonstrator

            env = gym.make(env_id, render_mode="rgb_array")
            demo, who = make_demonstrator(env_id, env.unwrapped), "the task's demonstrator (no shipped policy)"
            act_of = lambda obs, t, state: (demo.act(obs, t), None)  # noqa: E731
        else:
            path = _policy_to_show(env_id, args.policy)
            policy = ProMPPolicy.load(path, env=env_id, seed=args.seed)   # refuses another task's file
            env = gym.make(env_id, render_mode="rgb_array", **policy.env_kwargs)
            who = path
            act_of = lambda obs, t, state: policy.predict(obs, state=state)  # noqa: E731
        obs, _ = env.reset(seed=args.seed)
        state, done, t = None, False, 0
        while not done:
            act, state = act_of(obs, t, state)
            obs, _, term, trunc, _ = env.step(act)
            done, t = term or trunc, t + 1
        atomic_imsave(args.out, env.render())
        env.close()
        print(f"{env_id}, last frame of one episode of {who} -> {args.out}")
        return 0
    raise AssertionError(args.cmd)


if __name__ == "__main__":
    sys.exit(main())
