"""The training loop: refine an imitation policy by episodic weight-space RL (thesis Sec. 5.2).

:func:`refine` runs an ask/tell optimiser of :mod:`promp_gym.rl.optimizers` (PoWER,
episodic REPS, CMA-ES) or PPO on weights
(stable-baselines3) on :class:`~promp_gym.rl.wrapper.EpisodicWeightSpace` of the task,
with the rollouts of a batch spread over ``n_envs`` worker processes (a process pool, each
worker running its share of the batch: :class:`_Runner`; ``n_envs=1`` runs in-process; PPO
uses SB3's ``SubprocVecEnv``).

Reproducibility.  Every training rollout ``j`` of iteration ``i`` is seeded with
``SeedSequence([seed, i, j])`` (task reset and controller noise; ``j = 0`` for all of
them with ``common_random_numbers``, the default), every evaluation
rollout ``k`` with ``SeedSequence([seed, EVAL_STREAM, k])`` (the same evaluation
episodes at every evaluation, so the learning curve compares like with like).  A batch
is therefore a function of the optimiser state and the iteration only: the number of
workers does not change the numbers, and resuming from a checkpoint (optimiser state,
generator state, curve) continues exactly as the uninterrupted run (the ask/tell
optimisers; SB3 does not store its generators, so a resumed PPO run continues from the
saved model but not bit-identically).

Contextual tasks (``algorithm="contextual_reps"``, a contextual policy: its primitive a
:class:`~promp_gym.core.promp.ContextualProMP`, the task goal-conditioned).  Every rollout draws
its own context: rollout ``j`` of iteration ``i`` resets the task with its own seed (so
``common_random_numbers`` does not apply), the episode's desired goal gives the context ``s`` and
the features ``phi(s)`` of the policy (``context_features``, e.g. the localised ``"rbf"``
features of :mod:`promp_gym.policy`, whose settings travel with the policy to the workers and into
the refined policy); the upper-level policy of
:class:`~promp_gym.rl.optimizers.ContextualREPS` (Kupcsik et al. 2013) samples the whitened offset
``a ~ N(b + A phi(s), Sigma)`` around the conditioned ProMP's mean for ``s``
(:class:`~promp_gym.rl.wrapper.EpisodicWeightSpace`), the policy's model-based controller runs the
episode and its return is the REPS return.  ``b = 0, A = 0`` at the start: the search starts at the
conditioned ProMP for every context.  The evaluation episodes draw their contexts from the same task
distribution with their own fixed seeds (above), and the curve has a row for iteration 0 (the
conditioned ProMP before refinement) with each evaluation's per-episode successes.  The refined
policy is again a ``ContextualProMP``: ``O' = O + B A``, ``o' = o + B b`` (``B`` the whitening
factor), with the conditioned covariance.

Outputs in ``out_dir``: ``checkpoint.npz`` every ``checkpoint_every`` iterations
(atomic), ``curve.json`` and ``curve.png`` (episodes vs. success rate and return of the
current mean, evaluated every ``eval_every`` iterations), and the refined policy is
returned (the caller saves it; :func:`promp_gym.pipelines.train_task` writes it under ``policies/``) with
its provenance: ``metadata["training"]`` is the input policy's record with this run under
``"refinement"`` (:func:`refined_metadata`).

The refined policy executes ``N(mu_w + L m, Sigma_w)``, ``m`` the optimiser's mean in
whitened coordinates: the improved mean with the demonstrated covariance, which the
policy's controller turns into the demonstrated feedback gains (model-based, Sec. 2.4.4, or
model-free, Sec. 3.3: there the covariance couples the state and action weights, so the gains
``K_t`` of Eq. 3.22 stay the demonstrations' and the mean moves the reference and the feed-forward
``k_t`` together).  A mixture of primitives (Sec. 3.3.7) is refined as one vector, its
primitives' weights stacked (:func:`~promp_gym.rl.wrapper.weight_distribution`); the refined
policy is the mixture of the moved primitives with the same offsets and selection settings.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
import warnings
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from ..core.checks import count, flag, is_number, positive
from ..core.learning import nearest_spd
from ..core.promp import ProMP
from ..files import atomic_savefig, atomic_write_json
from .checkpoint import load_state, save_state, split_state
from .wrapper import (DEFAULT_UNSTABLE_RETURN, EpisodicWeightSpace, principal_factor, require_weight_vector,
                      weight_distribution)

__all__ = ["refine", "RefineResult", "ALGORITHMS", "episode_seed", "CheckpointWarning"]

ALGORITHMS = ("power", "reps", "cmaes", "ppo", "contextual_reps")
EVAL_STREAM = 1_000_003
#: default number of rollouts per iteration (PoWER / REPS; CMA-ES uses its own default)
DEFAULT_BATCH = 10
#: PPO acts in a box of +-1; this many whitened standard deviations per unit of action
PPO_ACTION_SCALE = 3.0


def episode_seed(seed: int, *keys: int) -> int:
    """A 31-bit seed derived from ``seed`` and the rollout's keys (iteration, index)."""
    return int(np.random.SeedSequence([int(seed), *[int(k) for k in keys]]).generate_state(1)[0] & 0x7FFFFFFF)


class CheckpointWarning(UserWarning):
    """:func:`refine` with an ``out_dir``: ``resume=True`` found no checkpoint there (a new run starts),
    or ``resume=False`` found one (the new run replaces it and the learning curve).  The CLI prints its
    own line for both and filters these."""


@dataclass
class RefineResult:
    """The refined policy, the learning curve and the run's provenance.

    ``provenance`` holds the run's settings and what it used (``iterations``, ``episodes_used``,
    ``unstable_rollouts``, ``wall_time_s``, ``n_envs``) and, for the context-free algorithms,
    ``mean_offset_whitened``: how far the refined mean lies from the imitation mean, ``||m||`` in
    whitened units (the demonstrations' standard deviations; a draw from the demonstrations lies
    about ``sqrt(dim)`` away), so that a refinement that left the demonstrated region shows.
    """

    policy: object
    curve: list = field(default_factory=list)
    provenance: dict = field(default_factory=dict)


# ------------------------------------------------------------------ rollouts
def _env_factory(spec: dict):
    """Picklable factory of the episodic env (for worker processes)."""

    def make():
        import promp_gym  # noqa: F401  (registers the tasks in the worker)
        from ..policy import ProMPPolicy

        if "context" in spec:
            return _contextual_env(spec)
        policy = ProMPPolicy(_promp_from_dict(spec), spec["env_id"], env_kwargs=spec["env_kwargs"],
                             controller=spec["controller"], **spec["controller_kwargs"])
        return EpisodicWeightSpace(gym.make(spec["env_id"], **spec["env_kwargs"]), policy,
                                   action_scale=spec["action_scale"], unstable_return=spec["unstable_return"],
                                   n_components=spec.get("n_components"))

    return make


def _fingerprint(spec: dict) -> str:
    """SHA-256 of a worker spec (the policy's weights and bases, its task arguments and controller
    settings): what a checkpoint was trained on, beyond the loop's settings."""
    tree, arrays = split_state(spec)
    h = hashlib.sha256(json.dumps(tree, sort_keys=True).encode())
    for k in range(len(arrays)):   # in the order split_state met them
        a = arrays[f"a{k}"]
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _checked_state(ckpt_path: str, settings: dict, fingerprint: str) -> dict:
    """The state of the checkpoint at ``ckpt_path``; ``ValueError`` if it was written with other
    ``settings``, for another policy or task (``fingerprint``, :func:`_fingerprint`; checkpoints
    written before it was recorded are not checked for it) or holds malformed progress counters."""
    state = load_state(ckpt_path)
    now = json.loads(json.dumps(settings))
    if state.get("settings") != now:
        old = state.get("settings") if isinstance(state.get("settings"), dict) else {}
        diff = "; ".join(f"{k}: checkpoint {old.get(k, '(absent)')!r}, now {now.get(k, '(absent)')!r}"
                         for k in sorted(set(old) | set(now)) if old.get(k) != now.get(k))
        raise ValueError(f"checkpoint {ckpt_path} was written with other settings ({diff}); resume=True continues "
                         f"the same run, so pass its settings, or write a new run to another out_dir")
    if state.get("policy", fingerprint) != fingerprint:
        raise ValueError(f"checkpoint {ckpt_path} was written for another policy or task (its weights, bases, task "
                         f"arguments or controller settings differ from the policy given now); resume=True continues "
                         f"the same run, so pass its policy, or write a new run to another out_dir")
    if "optimizer" not in state and "model" not in state:
        raise ValueError(f"checkpoint {ckpt_path} holds neither an optimiser nor a PPO model")
    for key in ("iteration", "episodes_used"):
        value = state.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"checkpoint {ckpt_path}: {key!r} must be a non-negative integer, got {value!r}")
    curve = state.get("curve")
    if not isinstance(curve, list) or not all(isinstance(row, dict) for row in curve):
        raise ValueError(f"checkpoint {ckpt_path}: 'curve' must be a list of rows, got {type(curve).__name__}")
    return state


def _resume(ckpt_path: str, settings: dict, fingerprint: str, n_iter: int):
    """``(optimizer, curve, iteration, episodes_used)`` of a checkpoint written with ``settings`` for the
    policy of ``fingerprint``, at most ``n_iter`` iterations in."""
    from .optimizers import optimizer_from_state

    state = _checked_state(ckpt_path, settings, fingerprint)
    if "optimizer" not in state:
        raise ValueError(f"checkpoint {ckpt_path} holds a PPO model, not an optimiser's state")
    if state["iteration"] > n_iter or len(state["curve"]) < state["iteration"]:   # (one row per iteration, and
        # contextual REPS's evaluation before the first)
        raise ValueError(f"checkpoint {ckpt_path}: iteration {state['iteration']} with {len(state['curve'])} curve "
                         f"rows does not fit a run of {n_iter} iterations")
    try:
        opt = optimizer_from_state(state["optimizer"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint {ckpt_path}: its optimiser state cannot be resumed: {exc}") from None
    return opt, state["curve"], state["iteration"], state["episodes_used"]


def _contextual_policy(spec: dict, promp_dict: dict):
    from ..core.basis import basis_from_config
    from ..core.promp import ContextualProMP
    from ..policy import ProMPPolicy

    # projected onto the SPD cone, as ContextualProMP's constructor did until it kept its input: the
    # contextual runs' outcomes follow round-off (see _refined_contextual_policy), and this keeps them
    promp = ContextualProMP(basis_from_config(promp_dict["basis"]), int(promp_dict["n_dof"]), promp_dict["gain"],
                            promp_dict["offset"], nearest_spd(promp_dict["weight_cov"]), float(promp_dict["duration"]))
    return ProMPPolicy(promp, spec["env_id"], env_kwargs=spec["env_kwargs"], context_dims=spec["context"]["dims"],
                       context_features=spec["context"]["features"],
                       context_feature_params=spec["context"].get("params"), **spec["controller_kwargs"])


def _contextual_env(spec: dict):
    policy = _contextual_policy(spec, spec["promp"])
    return EpisodicWeightSpace(gym.make(spec["env_id"], **spec["env_kwargs"]), policy,
                               action_scale=spec["action_scale"], unstable_return=spec["unstable_return"],
                               n_components=spec["context"]["n_components"])


def _contextual_promp_dict(promp) -> dict:
    return {"basis": promp.basis.config(), "n_dof": promp.n_dof, "duration": promp.duration,
            "gain": np.array(promp.gain), "offset": np.array(promp.offset), "weight_cov": np.array(promp.weight_cov)}


def _show_progress(bar, row: dict, n_episodes: int) -> None:
    """Advance the progress bar by one iteration's episodes; show the last evaluation."""
    if bar is None:
        return
    bar.update(n_episodes)
    if row["eval_success"] is not None:
        bar.set_postfix(success=f"{100 * row['eval_success']:.0f}%", ret=f"{row['eval_return']:.4g}")


def _should_stop(row: dict, iteration: int, stop_iteration, target_success) -> bool:
    """An interrupted run (``stop_iteration``) or a reached success target ends the loop."""
    if stop_iteration is not None and iteration >= stop_iteration:
        return True
    return target_success is not None and row["eval_success"] is not None and row["eval_success"] >= target_success


_WORKER_ENV = None


def _init_worker(spec):
    global _WORKER_ENV
    import signal

    # Ctrl-C reaches the whole process group: the main process stops the run (its checkpoint intact),
    # the workers finish their chunk quietly instead of printing a traceback each
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER_ENV = _env_factory(spec)()


def _run_rollouts(env, actions, seeds):
    out = np.zeros((len(actions), 3))
    for j, (a, s) in enumerate(zip(actions, seeds)):
        env.reset(seed=int(s))
        _, rew, _, _, info = env.step(a)
        out[j] = rew, bool(info.get("is_success", False)), bool(info.get("unstable", False))
    return out


def _run_chunk(actions, seeds):
    return _run_rollouts(_WORKER_ENV, actions, seeds)


class _Runner:
    """Runs batches of weight-space actions with explicit per-rollout seeds.

    With ``n_envs > 1`` every worker process gets one contiguous share of the batch and runs
    it in one call: a lock-step vector env (one reset and one step round trip per episode
    and worker) gave only a 1.37x speed-up on two cores.  A rollout depends on its own seed
    only, so the numbers do not depend on ``n_envs``.
    """

    def __init__(self, spec: dict, n_envs: int):
        self.n_envs = int(n_envs)
        if self.n_envs == 1:
            self.env, self.pool = _env_factory(spec)(), None
        else:
            from concurrent.futures import ProcessPoolExecutor

            self.env = None
            self.pool = ProcessPoolExecutor(max_workers=self.n_envs, initializer=_init_worker, initargs=(spec,))

    def run(self, actions, seeds):
        """Returns, successes and unstable flags of rollouts ``actions[j]`` with seed ``seeds[j]``."""
        actions = np.asarray(actions, dtype=np.float64)
        if self.pool is None:
            out = _run_rollouts(self.env, actions, seeds)
        else:
            bounds = np.linspace(0, len(actions), self.n_envs + 1).round().astype(int)
            parts = [(actions[i:j], list(seeds[i:j])) for i, j in zip(bounds[:-1], bounds[1:]) if j > i]
            out = np.concatenate(list(self.pool.map(_run_chunk, *zip(*parts))))
        return out[:, 0], out[:, 1].astype(bool), out[:, 2].astype(bool)

    def close(self):
        if self.pool is not None:
            self.pool.shutdown()
        elif self.env is not None:
            self.env.close()


# ------------------------------------------------------------------ the loop
def _spec_of(policy, env_id, action_scale, unstable_return):
    promp = ([p.to_dict() for p in policy.promp] if isinstance(policy.promp, list) else policy.promp.to_dict())
    return {"promp": promp, "env_id": env_id, "env_kwargs": dict(policy.env_kwargs),
            "controller": policy.controller_name, "controller_kwargs": dict(policy.controller_kwargs),
            "action_scale": float(action_scale), "unstable_return": float(unstable_return)}


def _promp_from_dict(spec: dict):
    """The (model-based or model-free) ProMP of a worker spec, or a mixture's list of them."""
    if spec["controller"] in ("model_free", "mixture"):
        from ..control.model_free import ModelFreeProMP

        if spec["controller"] == "mixture":
            return [ModelFreeProMP.from_dict(d) for d in spec["promp"]]
        return ModelFreeProMP.from_dict(spec["promp"])
    return ProMP.from_dict(spec["promp"])


def refined_metadata(policy, provenance: dict) -> dict:
    """The refined policy's metadata: how the input policy came about, and this run.

    ``training`` is the input policy's own ``metadata["training"]`` record (its demonstrations,
    demonstrator and fit settings: nothing of how it was made is lost), with ``method`` extended
    by ``+rl`` and this run's provenance under ``refinement``.  A refinement the input policy
    already had moves to ``earlier_refinements`` (oldest first), and the command that wrote the
    input file to ``input_command``: the refined policy was not written by it.  The input
    policy's measurements (its success rate at save time, ...) are not carried over: they
    describe another policy.  ``promp-gym train`` replaces this record by its own, which also
    holds the imitation's measured success.
    """
    training = dict((getattr(policy, "metadata", None) or {}).get("training") or {})
    if "refinement" in training:
        training["earlier_refinements"] = [*training.get("earlier_refinements", []), training.pop("refinement")]
    if "command" in training:
        training["input_command"] = training.pop("command")
    method = training.get("method")
    training["method"] = ("rl" if not isinstance(method, str) else
                          method if method.endswith("+rl") else f"{method}+rl")
    training["refinement"] = provenance
    return {"training": training}


def _refined_policy(policy, env_id, mean_action, action_scale, metadata, n_components=None):
    from ..policy import ProMPPolicy
    from .wrapper import weight_distribution, whitening_factor, with_mean

    mean, cov = weight_distribution(policy.promp)
    factor = whitening_factor(cov)[0] if n_components is None else principal_factor(cov, int(n_components))
    w = mean + factor @ (action_scale * np.asarray(mean_action, dtype=float))
    return ProMPPolicy(with_mean(policy.promp, w), env_id, env_kwargs=policy.env_kwargs, metadata=metadata,
                       controller=policy.controller_name, **policy.controller_kwargs)


def _write_curve(out_dir, curve, title):
    atomic_write_json(os.path.join(out_dir, "curve.json"), curve, indent=1)
    evals = [c for c in curve if c.get("eval_success") is not None]
    if not evals:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    ep = [c["episodes"] for c in evals]
    a1.plot(ep, [100 * c["eval_success"] for c in evals], "o-")
    a1.set_ylabel("success of the mean [%]")
    a1.set_ylim(-2, 102)
    a1.set_title(title)
    a2.plot(ep, [c["eval_return"] for c in evals], "o-", label="mean (evaluation)")
    batch = [c for c in curve if c.get("batch_return") is not None]
    a2.plot([c["episodes"] for c in batch], [c["batch_return"] for c in batch], ".", alpha=0.4,
            label="training batch")
    a2.set_ylabel("return")
    a2.set_xlabel("training episodes")
    a2.legend(loc="lower right")
    fig.tight_layout()
    try:
        atomic_savefig(fig, os.path.join(out_dir, "curve.png"), dpi=90)
    finally:
        plt.close(fig)


def _check_loop_args(seed, batch_size, eval_every, eval_episodes, checkpoint_every, target_success,
                     action_scale, min_batch: int = 1):
    """The loop settings every algorithm shares, validated: ``(batch or None, eval_every, eval_episodes,
    checkpoint_every, action_scale or None)``; a ``ValueError`` names the argument otherwise."""
    count("seed", seed, minimum=0)
    batch = None if batch_size is None else count("batch_size", batch_size)
    if batch is not None and batch < min_batch:
        raise ValueError(f"batch_size must be >= {min_batch} for this algorithm's update, got {batch}")
    eval_every = count("eval_every", eval_every)
    eval_episodes = count("eval_episodes", eval_episodes)
    checkpoint_every = count("checkpoint_every", checkpoint_every)
    if action_scale is not None:
        action_scale = positive("action_scale", action_scale)
    if target_success is not None:
        if not is_number(target_success) or not 0.0 <= float(target_success) <= 1.0:
            raise ValueError(f"target_success must be None or a success rate in [0, 1], got {target_success!r}")
    return batch, eval_every, eval_episodes, checkpoint_every, action_scale


def refine(policy, env_id: str | None = None, algorithm: str = "power", episodes: int = 1000, n_envs: int = 1,
           seed: int = 0, batch_size: int | None = None, eval_every: int = 5, eval_episodes: int = 20,
           out_dir: str | None = None, checkpoint_every: int = 5, resume: bool = False, progress: bool = True,
           action_scale: float | None = None, unstable_return: float = DEFAULT_UNSTABLE_RETURN,
           optimizer_kwargs: dict | None = None, start: str = "imitation", stop_iteration: int | None = None,
           target_success: float | None = None, common_random_numbers: bool | None = None,
           n_components: int | None = None, initial_std: float | None = None) -> RefineResult:
    """Refine ``policy`` on ``env_id`` by episodic RL in weight space.

    :param policy: the imitation :class:`~promp_gym.policy.ProMPPolicy`.
    :param env_id: the task (default: the policy's task).
    :param algorithm: ``"power"``, ``"reps"``, ``"cmaes"``, ``"ppo"`` or ``"contextual_reps"``
        (contextual policies on goal-conditioned tasks; module docstring).
    :param episodes: training budget in task episodes (evaluation episodes not counted), run in
        whole batches (``batch_size``, a CMA-ES population, a PPO rollout), so the last batch may
        end past it; ``provenance["episodes_used"]`` records the number run.
    :param n_envs: worker processes for the rollouts (1: in-process).
    :param seed: seed of everything random in the run.
    :param batch_size: rollouts per iteration (default 10; CMA-ES: its population, by default
        ``cma``'s ``4 + 3 ln dim``; PPO: the episodes of one rollout, default 32).
    :param eval_every: evaluate the current mean every this many iterations (and at the end).
    :param eval_episodes: episodes of each evaluation.
    :param out_dir: where checkpoints and the curve go (None: nothing is written).
    :param checkpoint_every: iterations between checkpoints.
    :param resume: continue from ``out_dir/checkpoint.npz`` (same settings required).
    :param action_scale: whitened standard deviations per unit of action (default 1;
        PPO 3, because SB3 clips its actions to the box of +-1).
    :param unstable_return: return of a blown-up rollout (recorded, never fatal).
    :param optimizer_kwargs: passed to the optimiser.
    :param start: ``"imitation"`` (the search starts at the policy's mean: 0 in whitened
        coordinates, sigma 1) or ``"random"`` (it starts at a random draw ``N(0, I)`` in the
        same coordinates, i.e. at a random sample of the *policy's* distribution).  Neither
        is demonstration-free by itself: for a from-scratch baseline pass a policy whose
        ProMP is a prior that saw no demonstrations (``scripts/bench_rl.py`` does: weights
        ``N(0, 0.1^2 I)``) and ``start="random"``.
    :param stop_iteration: stop after this iteration (tests use it to interrupt a run).
    :param target_success: stop early once an evaluation reaches this success rate.
    :param common_random_numbers: all rollouts of one iteration share one task seed (the
        same plant noise), as in PEGASUS (Ng & Jordan 2000, "PEGASUS: a policy search
        method for large MDPs and POMDPs", UAI): the returns of a batch then differ by what
        the weights do, not by the noise.  Iterations and evaluations keep independent
        seeds.  On the via-point task the plant noise gives returns a standard deviation of
        about 1e4, which drowns the differences between samples: with independent seeds
        (``False``) the success target is still reached, but the mean random-walks in
        directions that only cost effort (CMA-ES, demonstration seed 0, 1000 episodes:
        return of the mean -58k with independent seeds, -36k with common ones; the optimal
        controller's expected return is -32k).  Default (``None``): ``True``, except for
        ``"contextual_reps"``, where every rollout needs its own context and only ``False`` is
        allowed.
    :param n_components: search the leading ``n_components`` principal directions of the
        (conditioned) weight covariance (:class:`~promp_gym.rl.wrapper.EpisodicWeightSpace`), e.g. its
        rank, the number of demonstrations minus one; ``None`` (default): all ``d*K`` whitened weights.
        The refined policy's mean is ``mu_w + B m`` with ``B`` that principal factor.
    :param initial_std: ``"contextual_reps"`` only: the initial search standard deviation in
        whitened units (default 1, the demonstrations' spread).
    """
    from .optimizers import make_optimizer

    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
    require_weight_vector(policy)
    # integers only: None, 'abc', nan and inf crashed in int() without the argument's name, and 10.0 ran
    episodes = count("episodes", episodes)
    n_envs = count("n_envs", n_envs)
    if common_random_numbers is not None and not isinstance(common_random_numbers, (bool, np.bool_)):
        raise TypeError(f"common_random_numbers must be None, True or False, got {common_random_numbers!r}")
    if start not in ("imitation", "random"):
        raise ValueError(f"start must be 'imitation' or 'random', got {start!r}")
    resume = flag("resume", resume)    # a string such as "no" was true
    if stop_iteration is not None:
        stop_iteration = count("stop_iteration", stop_iteration)
    if resume and out_dir is None:
        raise ValueError("resume=True needs out_dir (where the checkpoint is)")
    if out_dir is not None:
        # said, not silent: a mistyped out_dir restarted a run, and resume=False replaced a previous one
        found = os.path.exists(os.path.join(out_dir, "checkpoint.npz"))
        if resume and not found:
            warnings.warn(f"resume=True: no checkpoint in {out_dir}; starting a new run", CheckpointWarning,
                          stacklevel=2)
        elif found and not resume:
            warnings.warn(f"a new run in {out_dir} replaces its checkpoint and learning curve (resume=True "
                          "continues that run)", CheckpointWarning, stacklevel=2)
    env_id = env_id or policy.env_id
    if env_id is None:
        raise ValueError("env_id is needed: the policy names no task")
    if isinstance(n_components, np.integer) and not isinstance(n_components, np.bool_):
        # recorded in settings, checkpoints and the policy's metadata, which are JSON: a numpy integer
        # trained and then failed at the save (the other settings are converted where they are recorded)
        n_components = int(n_components)
    contextual_policy = bool(getattr(policy, "contextual", False))
    if algorithm == "contextual_reps":
        return _refine_contextual(policy, env_id, episodes, n_envs, seed, batch_size, eval_every, eval_episodes,
                                  out_dir, checkpoint_every, resume, progress, action_scale, unstable_return,
                                  optimizer_kwargs, start, stop_iteration, target_success, common_random_numbers,
                                  n_components, initial_std)
    if contextual_policy:
        raise ValueError(f"algorithm must be 'contextual_reps' for a contextual policy (ContextualProMP), got "
                         f"{algorithm!r}")
    if initial_std is not None:
        raise ValueError(f"initial_std applies to algorithm='contextual_reps' only, got initial_std={initial_std!r} "
                         f"with algorithm={algorithm!r}")
    common_random_numbers = True if common_random_numbers is None else common_random_numbers
    batch_size, eval_every, eval_episodes, checkpoint_every, action_scale = _check_loop_args(
        seed, batch_size, eval_every, eval_episodes, checkpoint_every, target_success, action_scale,
        min_batch=1 if algorithm == "ppo" else 2)
    scale = float(action_scale if action_scale is not None else (PPO_ACTION_SCALE if algorithm == "ppo" else 1.0))
    settings = {"algorithm": algorithm, "episodes": int(episodes), "seed": int(seed), "batch_size": batch_size,
                "eval_every": int(eval_every), "eval_episodes": int(eval_episodes), "action_scale": scale,
                "unstable_return": float(unstable_return), "optimizer_kwargs": dict(optimizer_kwargs or {}),
                "start": start, "env_id": env_id, "common_random_numbers": bool(common_random_numbers)}
    spec = _spec_of(policy, env_id, scale, unstable_return)
    weight_cov = weight_distribution(policy.promp)[1]
    if n_components is not None:
        # recorded only when used, so that runs (and their checkpoints and files) without it are unchanged
        settings["n_components"] = spec["n_components"] = n_components
        principal_factor(weight_cov, n_components)   # its range and the covariance's rank, now
    fingerprint = _fingerprint(spec)
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    if algorithm == "ppo":
        return _refine_ppo(policy, spec, fingerprint, settings, n_envs, out_dir, progress, resume, target_success,
                           checkpoint_every, stop_iteration)

    task = gym.make(env_id, **policy.env_kwargs)
    has_context = getattr(task.unwrapped, "context_space", None) is not None
    task.close()
    if has_context:
        raise ValueError("this task has a context: refine a ContextualProMP policy with algorithm='contextual_reps' "
                         "(or use algorithm='ppo'); the other optimisers search one weight vector for all contexts")
    dim = weight_cov.shape[0] if n_components is None else int(n_components)
    start_mean = (np.zeros(dim) if start == "imitation"
                  else np.random.default_rng(episode_seed(seed, 7_000_001)).standard_normal(dim))
    ckpt_path = os.path.join(out_dir, "checkpoint.npz") if out_dir else None
    curve, iteration, used = [], 0, 0
    opt_kwargs = dict(optimizer_kwargs or {})
    if algorithm == "cmaes" and batch_size is not None:   # a CMA-ES batch is its population
        if opt_kwargs.setdefault("popsize", batch_size) != batch_size:
            raise ValueError(f"batch_size={batch_size} and optimizer_kwargs popsize={opt_kwargs['popsize']} disagree: "
                             f"a CMA-ES iteration is one population; give one of the two")
    opt = make_optimizer(algorithm, dim, mean=start_mean, sigma=1.0, seed=seed, **opt_kwargs)
    popsize = int(batch_size or getattr(opt, "required_batch_size", None) or DEFAULT_BATCH)
    settings["popsize"] = popsize
    n_iter = math.ceil(episodes / popsize)
    if resume and ckpt_path and os.path.exists(ckpt_path):
        opt, curve, iteration, used = _resume(ckpt_path, settings, fingerprint, n_iter)
    eval_seeds = [episode_seed(seed, EVAL_STREAM, k) for k in range(eval_episodes)]
    runner = _Runner(spec, n_envs)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_iter * popsize, initial=used, desc=f"{algorithm} {env_id}", unit="ep")
    t0 = time.perf_counter()
    try:
        while iteration < n_iter:
            seeds = [episode_seed(seed, iteration, 0 if common_random_numbers else j) for j in range(popsize)]
            samples = opt.ask(popsize)
            rets, succ, bad = runner.run(samples / scale, seeds)
            opt.tell(samples, rets)
            iteration += 1
            used += popsize
            row = {"iteration": iteration, "episodes": used, "batch_return": float(np.mean(rets)),
                   "batch_success": float(np.mean(succ)), "unstable": int(bad.sum()),
                   "eval_success": None, "eval_return": None}
            if iteration % eval_every == 0 or iteration == n_iter:
                er, es, _ = runner.run(np.tile(np.asarray(opt.mean) / scale, (eval_episodes, 1)), eval_seeds)
                row["eval_success"], row["eval_return"] = float(np.mean(es)), float(np.mean(er))
            curve.append(row)
            _show_progress(bar, row, popsize)
            if ckpt_path and (iteration % checkpoint_every == 0 or iteration == n_iter):
                save_state(ckpt_path, {"settings": settings, "policy": fingerprint, "optimizer": opt.state_dict(),
                                       "curve": curve,
                                       "iteration": iteration, "episodes_used": used})
            if out_dir:
                _write_curve(out_dir, curve, f"{algorithm} on {env_id}")
            if _should_stop(row, iteration, stop_iteration, target_success):
                break
    finally:
        runner.close()
        if bar is not None:
            bar.close()
    provenance = {**settings, "iterations": iteration, "episodes_used": used,
                  "unstable_rollouts": int(sum(c["unstable"] for c in curve)),
                  "wall_time_s": time.perf_counter() - t0, "n_envs": int(n_envs),
                  "mean_offset_whitened": float(np.linalg.norm(opt.mean))}
    # the rollouts ran the action m / scale (whitened offset m): the same offset, as an action
    refined = _refined_policy(policy, env_id, np.asarray(opt.mean) / scale, scale, refined_metadata(policy, provenance),
                              n_components)
    return RefineResult(refined, curve, provenance)


def _refine_ppo(policy, spec, fingerprint, settings, n_envs, out_dir, progress, resume, target_success, checkpoint_every,
                stop_iteration):
    """PPO on weights (Otto et al. 2022) with stable-baselines3 on the episodic env.

    One PPO rollout (``n_steps * n_envs`` episodes) is one iteration of the curve.  SB3 calls the
    rollout-end callback before its gradient steps on that rollout, so row ``r`` (``episodes`` =
    the episodes collected so far) evaluates the policy after ``r - 1`` updates: read off this
    curve, episodes-to-target count one rollout more than the policy has learned from.  A last
    row, at the episode count of the last rollout, evaluates the policy after all updates (the one
    returned), so the curve has ``iterations + 1`` rows (the ask/tell optimisers' curves have one
    row per evaluated iteration, from iteration 1; the contextual one adds iteration 0).  The
    budget is run in whole rollouts (``episodes_used`` records the number).  ``out_dir/checkpoint.npz``
    holds, in one atomically written file, the SB3 model (its own zip format, as bytes), the
    running reward statistics of ``VecNormalize``, the curve and the settings.  It is written
    every ``checkpoint_every`` rollouts and at the end, and ``resume=True`` continues the budget
    from there (a finished run trains no further).  SB3 does not store its generators, so the
    continuation is not bit-identical to an uninterrupted run.  The rollouts of a batch come
    from SB3's vectorised env seeded once with ``seed``, so, unlike the ask/tell optimisers,
    the numbers depend on ``n_envs``.
    """
    import io

    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    episodes, seed = settings["episodes"], settings["seed"]
    batch = int(settings["batch_size"] or 32)
    n_steps = max(1, batch // n_envs)
    settings["popsize"] = n_steps * n_envs
    settings["n_envs"] = int(n_envs)          # PPO's rollouts depend on it (docstring)
    ckpt = os.path.join(out_dir, "checkpoint.npz") if out_dir else None
    state = _checked_state(ckpt, settings, fingerprint) if resume and ckpt and os.path.exists(ckpt) else None
    fns = [_env_factory(spec) for _ in range(n_envs)]
    venv = DummyVecEnv(fns) if n_envs == 1 else SubprocVecEnv(fns)
    venv.seed(seed)
    # Episode returns of about -5e4 make the value loss dominate PPO's single clipped gradient,
    # and the policy does not move (measured: |mean action| 0.015 after 1024 episodes); the
    # rewards are normalised by their running std, the observation (a constant) is not.
    venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=0.0)
    curve: list = [] if state is None else list(state["curve"])
    eval_seeds = [episode_seed(seed, EVAL_STREAM, k) for k in range(settings["eval_episodes"])]
    eval_runner = _Runner(spec, n_envs)
    obs1 = np.ones((1, 1), dtype=np.float32)

    def mean_action(model):
        act, _ = model.predict(obs1, deterministic=True)
        return np.asarray(act, dtype=float)[0]

    def save(model, rollouts):
        buf = io.BytesIO()
        model.save(buf)
        save_state(ckpt, {"settings": settings, "policy": fingerprint, "curve": curve, "iteration": int(rollouts),
                          "episodes_used": int(model.num_timesteps),
                          "model": np.frombuffer(buf.getvalue(), dtype=np.uint8).copy(),
                          "reward_stats": {"mean": np.asarray(venv.ret_rms.mean, dtype=float),
                                           "var": np.asarray(venv.ret_rms.var, dtype=float),
                                           "count": float(venv.ret_rms.count)}})

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=episodes, initial=0 if state is None else int(state["episodes_used"]),
                   desc=f"ppo {settings['env_id']}", unit="ep")

    class Recorder(BaseCallback):
        """Curve rows per PPO rollout; every training episode's ``unstable`` and ``is_success`` (from
        the episodic env's ``info``) are counted, so blown-up rollouts are recorded as for the
        other optimisers (they are scored ``unstable_return`` by the env and never stop training).
        Training stops after the rollout whose evaluation reaches ``target_success`` or whose
        number is ``stop_iteration``."""

        def __init__(self, rollouts):
            super().__init__()
            self.rollouts = rollouts
            self.stop = False
            self.unstable, self.successes, self.returns = 0, 0, []

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                self.unstable += int(bool(info.get("unstable", False)))
                self.successes += int(bool(info.get("is_success", False)))
            # the episodic env's rewards before VecNormalize (the rollout buffer holds the normalised
            # ones): what the other optimisers record as batch_return
            self.returns.extend(np.asarray(self.training_env.get_original_reward(), dtype=float).ravel().tolist())
            return not self.stop

        def _on_rollout_end(self) -> None:
            self.rollouts += 1
            n = len(self.returns)
            row = {"iteration": self.rollouts, "episodes": int(self.num_timesteps),
                   "batch_return": float(np.mean(self.returns)) if n else None,
                   "batch_success": self.successes / n if n else None,
                   "unstable": self.unstable, "eval_success": None, "eval_return": None}
            self.unstable, self.successes, self.returns = 0, 0, []
            if self.rollouts % settings["eval_every"] == 0:
                er, es, _ = eval_runner.run(np.tile(np.clip(mean_action(self.model), -1, 1),
                                                    (len(eval_seeds), 1)), eval_seeds)
                row["eval_success"], row["eval_return"] = float(np.mean(es)), float(np.mean(er))
            curve.append(row)
            if bar is not None:
                bar.update(int(self.num_timesteps) - bar.n)
            if ckpt and self.rollouts % checkpoint_every == 0:
                save(self.model, self.rollouts)
            if out_dir:
                _write_curve(out_dir, curve, f"ppo on {settings['env_id']}")
            # the rollout's gradient steps still run; the next environment step ends learn() (its n_envs
            # episodes are counted in episodes_used)
            self.stop = _should_stop(row, self.rollouts, stop_iteration, target_success)

    t0 = time.perf_counter()
    try:
        if state is not None:
            model = PPO.load(io.BytesIO(np.asarray(state["model"], dtype=np.uint8).tobytes()), env=venv,
                             device="cpu")
            stats = state["reward_stats"]
            venv.ret_rms.mean, venv.ret_rms.var = np.asarray(stats["mean"]), np.asarray(stats["var"])
            venv.ret_rms.count = float(stats["count"])
        else:
            # learning rate 1e-4 instead of SB3's 3e-4: with 3e-4 the weights reached 97% success
            # after 320 episodes and then drifted away (43% at 1000); 1e-4 reached 96% after 512
            # and held >= 93% to 1000 (one pilot run: demonstration seed 1000, refine seed 1)
            ppo_kwargs = {"learning_rate": 1e-4, **settings["optimizer_kwargs"]}
            model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(64, n_steps * n_envs), seed=seed,
                        verbose=0, device="cpu", **ppo_kwargs)
        recorder = Recorder(0 if state is None else int(state["iteration"]))
        remaining = episodes - int(model.num_timesteps)
        if remaining > 0:
            # with reset_num_timesteps=False SB3 adds total_timesteps to the steps already done
            model.learn(total_timesteps=remaining, callback=recorder, reset_num_timesteps=state is None)
        if ckpt:
            save(model, recorder.rollouts)
        final = np.clip(mean_action(model), -1, 1)
        er, es, _ = eval_runner.run(np.tile(final, (len(eval_seeds), 1)), eval_seeds)
        curve.append({"iteration": len(curve) + 1, "episodes": int(model.num_timesteps), "batch_return": None,
                      "batch_success": None, "unstable": 0, "eval_success": float(np.mean(es)),
                      "eval_return": float(np.mean(er))})
        if out_dir:
            _write_curve(out_dir, curve, f"ppo on {settings['env_id']}")
    finally:
        venv.close()
        eval_runner.close()
        if bar is not None:
            bar.close()
    provenance = {**settings, "iterations": int(recorder.rollouts), "episodes_used": int(model.num_timesteps),
                  "wall_time_s": time.perf_counter() - t0, "n_envs": int(n_envs),
                  "unstable_rollouts": int(sum(c["unstable"] for c in curve)),
                  "mean_offset_whitened": float(np.linalg.norm(settings["action_scale"] * np.asarray(final)))}
    refined = _refined_policy(policy, settings["env_id"], final, settings["action_scale"],
                              refined_metadata(policy, provenance), settings.get("n_components"))
    return RefineResult(refined, curve, provenance)


# ------------------------------------------------------------------ contextual REPS


def _refine_contextual(policy, env_id, episodes, n_envs, seed, batch_size, eval_every, eval_episodes, out_dir,
                       checkpoint_every, resume, progress, action_scale, unstable_return, optimizer_kwargs, start,
                       stop_iteration, target_success, common_random_numbers, n_components, initial_std):
    """Contextual episodic REPS on a contextual policy (module docstring)."""
    from ..policy import context_feature_vector
    from .optimizers import make_optimizer

    if not getattr(policy, "contextual", False):
        raise ValueError("algorithm='contextual_reps' needs a contextual policy: a ProMPPolicy of a ContextualProMP "
                         f"on a goal-conditioned task, got a policy of a {type(policy.promp).__name__}")
    if common_random_numbers:
        raise ValueError("common_random_numbers must be False (or None) for algorithm='contextual_reps': every "
                         "rollout draws its own context from its own task seed")
    batch, eval_every, eval_episodes, checkpoint_every, scale = _check_loop_args(
        seed, batch_size, eval_every, eval_episodes, checkpoint_every, target_success, action_scale, min_batch=2)
    batch = DEFAULT_BATCH if batch is None else batch
    scale = 1.0 if scale is None else scale
    std0 = 1.0 if initial_std is None else positive("initial_std", initial_std)
    okw = dict(optimizer_kwargs or {})
    if "n_context" in okw:
        raise ValueError("optimizer_kwargs must not set n_context: it is the length of the policy's context "
                         "features phi(s)")
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    spec = {"promp": _contextual_promp_dict(policy.promp), "env_id": env_id, "env_kwargs": dict(policy.env_kwargs),
            "controller_kwargs": dict(policy.controller_kwargs), "action_scale": scale,
            "unstable_return": float(unstable_return),
            "context": {"dims": list(policy.context_dims), "features": policy.context_features,
                        "params": policy.context_feature_params, "n_components": n_components}}
    fingerprint = _fingerprint(spec)
    local = _contextual_env(spec)   # validates n_components; reads the contexts of the rollouts' seeds
    dim = local.action_space.shape[0]
    features, feature_params = policy.context_features, policy.context_feature_params

    def contexts_of(seeds):
        rows = []
        for sd in seeds:
            local.reset(seed=int(sd))
            rows.append(local.context)
        s = np.array(rows, dtype=float)
        return s, context_feature_vector(s, features, feature_params)

    settings = {"algorithm": "contextual_reps", "episodes": int(episodes), "seed": int(seed), "batch_size": batch,
                "eval_every": eval_every, "eval_episodes": eval_episodes, "action_scale": scale,
                "unstable_return": float(unstable_return), "optimizer_kwargs": okw, "start": start,
                "env_id": env_id, "common_random_numbers": False, "n_components": n_components,
                "initial_std": std0, "context_dims": list(policy.context_dims), "context_features": features,
                "popsize": batch}
    if feature_params is not None:   # (absent for linear/quadratic: their checkpoints stay resumable)
        settings["context_feature_params"] = feature_params
    start_mean = (np.zeros(dim) if start == "imitation"
                  else std0 * np.random.default_rng(episode_seed(seed, 7_000_001)).standard_normal(dim))
    n_feat = context_feature_vector(np.zeros(len(policy.context_dims)), features, feature_params).shape[0]
    opt = make_optimizer("contextual_reps", dim, mean=start_mean, sigma=std0, seed=int(seed), n_context=n_feat,
                         **okw)
    ckpt_path = os.path.join(out_dir, "checkpoint.npz") if out_dir else None
    eval_seeds = [episode_seed(seed, EVAL_STREAM, k) for k in range(eval_episodes)]
    eval_ctx, eval_phi = contexts_of(eval_seeds)
    curve, iteration, used = [], 0, 0
    n_iter = math.ceil(episodes / batch)
    if resume and ckpt_path and os.path.exists(ckpt_path):
        opt, curve, iteration, used = _resume(ckpt_path, settings, fingerprint, n_iter)
    runner = _Runner(spec, n_envs)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_iter * batch, initial=used, desc=f"contextual_reps {env_id}", unit="ep")

    def evaluate(row):
        er, es, _ = runner.run(opt.mean_for(eval_phi) / scale, eval_seeds)
        row["eval_success"], row["eval_return"] = float(np.mean(es)), float(np.mean(er))
        row["eval_successes"] = es.astype(int).tolist()
        row["eval_returns"] = er.tolist()

    def save():
        if ckpt_path:
            save_state(ckpt_path, {"settings": settings, "policy": fingerprint, "optimizer": opt.state_dict(),
                                   "curve": curve,
                                   "iteration": iteration, "episodes_used": used})
        if out_dir:
            _write_curve(out_dir, curve, f"contextual_reps on {env_id}")

    t0 = time.perf_counter()
    try:
        if not curve:   # iteration 0: the conditioned ProMP before refinement
            row = {"iteration": 0, "episodes": 0, "batch_return": None, "batch_success": None, "unstable": 0,
                   "eval_success": None, "eval_return": None}
            evaluate(row)
            curve.append(row)
            save()
        while iteration < n_iter:
            seeds = [episode_seed(seed, iteration, j) for j in range(batch)]
            _, phi = contexts_of(seeds)
            samples = opt.ask(batch, contexts=phi)
            rets, succ, bad = runner.run(samples / scale, seeds)
            opt.tell(samples, rets, contexts=phi)
            iteration += 1
            used += batch
            row = {"iteration": iteration, "episodes": used, "batch_return": float(np.mean(rets)),
                   "batch_success": float(np.mean(succ)), "unstable": int(bad.sum()),
                   "eval_success": None, "eval_return": None}
            if iteration % eval_every == 0 or iteration == n_iter:
                evaluate(row)
            curve.append(row)
            _show_progress(bar, row, batch)
            if iteration % checkpoint_every == 0 or iteration == n_iter:
                save()
            elif out_dir:
                _write_curve(out_dir, curve, f"contextual_reps on {env_id}")
            if _should_stop(row, iteration, stop_iteration, target_success):
                break
    finally:
        runner.close()
        local.close()
        if bar is not None:
            bar.close()
    provenance = {**settings, "iterations": iteration, "episodes_used": used,
                  "unstable_rollouts": int(sum(c["unstable"] for c in curve)),
                  "wall_time_s": time.perf_counter() - t0, "n_envs": int(n_envs),
                  "eval_seeds": [int(x) for x in eval_seeds], "eval_contexts": eval_ctx.tolist()}
    refined = _refined_contextual_policy(policy, env_id, local.chol, opt, refined_metadata(policy, _jsonable(provenance)))
    return RefineResult(refined, curve, provenance)


def _jsonable(d):
    return json.loads(json.dumps(d))


def _refined_contextual_policy(policy, env_id, factor, opt, metadata):
    """``O' = O + B A``, ``o' = o + B b``: the upper-level mean in weight space (module docstring)."""
    from ..core.promp import ContextualProMP
    from ..policy import ProMPPolicy

    p = policy.promp
    # projected as the constructor did until it kept its input (its docstring): a round-off change of
    # this covariance moved the documented hockey refinement from 65 to 70 of 100 (README), so the
    # shipped measurements keep the old arithmetic
    promp = ContextualProMP(p.basis, p.n_dof, p.gain + factor @ opt.gain, p.offset + factor @ opt.mean,
                            nearest_spd(p.weight_cov), p.duration)
    return ProMPPolicy(promp, env_id, env_kwargs=policy.env_kwargs, metadata=metadata,
                       context_dims=policy.context_dims, context_features=policy.context_features,
                       context_feature_params=policy.context_feature_params,
                       **policy.controller_kwargs)
