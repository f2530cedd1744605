"""``ProMPPolicy``: a ProMP run by a stochastic feedback controller, behind SB3's policy interface.

Three controllers: ``"model_based"`` (Sec. 2.4.4: a :class:`~promp_gym.core.promp.ProMP` and
the task's plant model), ``"model_free"`` (Sec. 3.3: a
:class:`~promp_gym.control.model_free.ModelFreeProMP` over ``[q, qdot, s, u]``, no model) and
``"mixture"`` (Sec. 3.3.7: a list of model-free ProMPs with time offsets, the most likely one
acting).  The model-free controllers see ``y = [q, qdot, s]``, built from the observation with
the environment's ``state_from_observation`` and ``sensor_from_observation``.

``predict(observation, state=None, episode_start=None, deterministic=False)`` follows
Stable-Baselines3's ``PolicyPredictor`` protocol, so ``evaluate_policy(policy, env)``
works unchanged: observations may be batched ``(n_envs, obs_dim)``, the per-environment
time index is the recurrent ``state`` (a 1-tuple holding an ``(n_envs,)`` int array; a
mixture's state adds each episode's history scores, ``(t, scores)``), and it is reset to 0
where ``episode_start`` is true.  The actions depend on the observation and the state only, so
one policy can serve several independent rollouts, each with its own state.  ``deterministic=True`` switches the
controller's injected noise off (the plant's own noise is, of course, still there).

Episode boundaries.  ``episode_start`` marks the *first observation of an episode*, as SB3's
``VecEnv`` hands it over (a done step returns the reset observation) and as gymnasium's vector
envs do with ``vector_kwargs={"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}``:
there ``episode_start = terminated | truncated`` of the last step.  Gymnasium's default,
``NEXT_STEP``, returns the terminal observation with the done flag and the reset observation one
step later (that step's action is ignored): pass the done flags one step late
(``episode_start, last_done = last_done, terminated | truncated``).  Passed at once they restart
the clock on the terminal observation, and every later episode runs one step ahead of its
primitive; nothing in the observation shows it, so the policy cannot tell.  Measured on the
shipped policies (``python scripts/diagnose_vector_autoreset.py --json
scripts/results/diag_vector_autoreset.json``, 100 episodes, 2 envs): ViaPoint-v0 succeeds in 81 %
that way against 100 % in either right pattern, QuadLinkViaPoint-v1 in 34 % against 99 %.  A time index
past the episode's ``horizon`` steps (a new episode without ``episode_start``) raises
``ValueError``: the controller would run it on its last step's gains.

Contextual primitives (Eq. 2.23).  A :class:`~promp_gym.core.promp.ContextualProMP` with the
model-based controller makes a *contextual* policy for goal-conditioned tasks (gymnasium-robotics
``GoalEnv`` dict observations): the context ``s`` is read from the observation's
``desired_goal`` (the components ``context_dims``; constant within a hockey episode), the
primitive is conditioned on the context features ``phi(s)`` (``context_features``: ``"linear"``,
``phi(s) = s``, ``"quadratic"``, ``phi(s) = [s, s_j s_k (j <= k)]``, or ``"rbf"``,
``phi(s) = [s, b(s)]``, below) and the controller for that context is built from
``N(O phi(s) + o, Sigma_w)`` (cached per context, so the actions depend on the observation and the
time index in ``state`` only).  The controller closes its loop on the state in the observation, the
measured arm state: that is all an SB3 predictor sees.  The hockey experiments of Fig. 2.12
(:func:`promp_gym.experiments.hockey.execute`, default ``feedback="reference"``) close it on the
reference the arm's inverse-dynamics loop tracks, started at a sample of the ProMP's start
distribution through the env's ``set_reference_state``, which the policy interface cannot call;
``scripts/bench_hockey.py --feedback measured`` runs the experiments this policy's way (its
docstring has the pilot that compared the two).

``"rbf"`` features are *localised*: ``b(s)`` are normalised Gaussian radial bases
(:func:`~promp_gym.core.basis.normalised_gaussians`) with ``n_centres`` centres spread evenly over
a declared context range ``[low, high]`` per dimension (a tensor-product grid of
``n_centres**n`` functions for an ``n``-D context, normalised over the grid) and standard
deviation ``width`` centre spacings (``context_feature_params = {"low": ..., "high": ...,
"n_centres": 7, "width": 1.0}``; ``low``/``high`` required, scalars or one number per
dimension).  Why: a global map such as ``[s, s^2]`` couples all contexts, so a correction that
the edges of the range need also moves the centre (issue 5, ``scripts/bench_hockey_rl.py``); a
gain column of ``b_k`` changes the primitive only near centre ``k``.  Outside ``[low, high]`` the
nearest edge function tends to 1, so corrections extrapolate as constants.  The ``s`` column
carries the fitted linear map of Eq. 2.23; with zero ``b`` columns the policy is exactly the
linearly conditioned ProMP.  ``predict`` accepts the dict
observation (single or batched: each entry with a leading ``n_envs`` axis), which is what SB3
passes for ``Dict`` observation spaces.  Their policy files (format version 3) hold the context
map ``O``, ``o`` and ``Sigma_w`` and the context settings.

Policy files are ``.npz`` read with ``allow_pickle=False``: the weight distribution as
arrays plus a JSON ``metadata`` entry (task ID, env version and arguments, basis,
controller settings, how it was trained, success rate at save time).  Truncated,
foreign or mismatched files raise ``ValueError`` with the reason.
"""
from __future__ import annotations

import json
import warnings
from collections import OrderedDict

import gymnasium as gym
import numpy as np

from .control.mixture import PrimitiveMixture
from .control.model_based import ModelBasedController
from .control.model_free import ModelFreeController, ModelFreeProMP
from .core.basis import basis_from_config, normalised_gaussians
from .core.checks import seed as check_seed
from .core.learning import check_psd
from .core.promp import BlendedDistribution, ContextualProMP, ProMP
from .files import ARCHIVE_ERRORS, atomic_save_npz, header_number, npz_problem, open_npz

__all__ = ["ProMPPolicy", "context_feature_vector", "context_feature_params", "n_context_features", "CONTEXT_FEATURES",
           "RBF_CENTRES", "RBF_WIDTH"]

#: context feature maps of a contextual policy (see the module docstring).
CONTEXT_FEATURES = ("linear", "quadratic", "rbf")
#: default number of ``"rbf"`` centres per context dimension
RBF_CENTRES = 7
#: default ``"rbf"`` standard deviation in centre spacings (neighbours one standard deviation apart,
#: the default of the phase basis, :class:`~promp_gym.core.basis.GaussianBasis`)
RBF_WIDTH = 1.0
_RBF_KEYS = ("low", "high", "n_centres", "width")


def _check_kind(kind) -> str:
    if kind not in CONTEXT_FEATURES:
        raise ValueError(f"context_features must be one of {CONTEXT_FEATURES}, got {kind!r}")
    return kind


def context_feature_params(kind: str, n_context: int, params=None) -> dict | None:
    """Validated settings of the feature map ``kind``: ``None`` for ``"linear"``/``"quadratic"``,
    ``{"low": [...], "high": [...], "n_centres": K, "width": w}`` for ``"rbf"`` (module docstring)."""
    _check_kind(kind)
    if kind != "rbf":
        if params:
            raise ValueError(f"context_feature_params apply to context_features='rbf' only, got {params!r} "
                             f"with context_features={kind!r}")
        return None
    if not isinstance(params, dict):
        raise ValueError("context_feature_params must be a dict with the declared context range 'low' and 'high' "
                         f"for context_features='rbf', got {params!r}")
    unknown = sorted(set(params) - set(_RBF_KEYS))
    if unknown or "low" not in params or "high" not in params:
        raise ValueError(f"context_feature_params must have the keys 'low', 'high' and optionally 'n_centres', "
                         f"'width', got {sorted(params)}")
    n = int(n_context)
    try:
        low = np.broadcast_to(np.asarray(params["low"], dtype=float), (n,)).tolist()
        high = np.broadcast_to(np.asarray(params["high"], dtype=float), (n,)).tolist()
    except (TypeError, ValueError):
        raise ValueError(f"context_feature_params 'low' and 'high' must be a number or {n} numbers, got "
                         f"{params['low']!r}, {params['high']!r}") from None
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(np.array(low) < np.array(high))):
        raise ValueError(f"context_feature_params needs finite low < high in every dimension, got low={low}, "
                         f"high={high}")
    k = params.get("n_centres", RBF_CENTRES)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 2:
        raise ValueError(f"context_feature_params 'n_centres' must be an integer >= 2, got {k!r}")
    w = params.get("width", RBF_WIDTH)
    if isinstance(w, bool) or not isinstance(w, (int, float, np.number)) or not np.isfinite(w) or w <= 0:
        raise ValueError(f"context_feature_params 'width' must be a positive number (centre spacings), got {w!r}")
    return {"low": low, "high": high, "n_centres": int(k), "width": float(w)}


def n_context_features(n_context: int, kind: str, params=None) -> int:
    """Length of ``phi(s)`` for an ``n_context``-dimensional context (``params``: ``"rbf"`` only)."""
    _check_kind(kind)
    if kind == "linear":
        return n_context
    if kind == "quadratic":
        return n_context + n_context * (n_context + 1) // 2
    return n_context + context_feature_params(kind, n_context, params)["n_centres"] ** n_context


def context_feature_vector(context, kind: str = "linear", params=None) -> np.ndarray:
    """``phi(s)`` of a context ``(n,)`` or a batch ``(m, n)``: ``s`` (``"linear"``),
    ``[s, s_j s_k (j <= k)]`` (``"quadratic"``) or ``[s, b(s)]`` (``"rbf"``, ``params`` as in
    :func:`context_feature_params`; module docstring)."""
    s = np.asarray(context, dtype=float)
    p = context_feature_params(kind, s.shape[-1], params)
    if kind == "linear":
        return s.copy()
    if kind == "quadratic":
        j, k = np.triu_indices(s.shape[-1])
        return np.concatenate([s, s[..., j] * s[..., k]], axis=-1)
    n = s.shape[-1]
    grid = None
    for d in range(n):
        centres = np.linspace(p["low"][d], p["high"][d], p["n_centres"])
        b = normalised_gaussians(s[..., d], centres, p["width"] * (centres[1] - centres[0]))
        grid = b if grid is None else (grid[..., :, None] * b[..., None, :]).reshape(*s.shape[:-1], -1)
    return np.concatenate([s, grid], axis=-1)

_FORMAT = "promp-gym-policy"
# version 1: model-based files (one weight distribution); version 2 adds the model-free
# controllers (one set of arrays per primitive).  Model-based files are still written as
# version 1, byte for byte as before, so that the shipped ViaPoint files do not change.
# Version 3 is the contextual model-based policy (arrays context_gain, context_offset,
# weight_cov; metadata "context": dims and features), and only that: a version-3 file without
# "context" is from a future promp-gym; the other policies keep their versions.
_FORMAT_VERSION = 2
_CONTEXT_FORMAT_VERSION = 3
_CONTEXT_ARRAYS = ("context_gain", "context_offset", "weight_cov")
_CONTROLLERS = ("model_based", "model_free", "mixture")
_MODEL_FREE = ("model_free", "mixture")
# the per-primitive arrays of a model-free policy file ("p<j>_<name>")
_PRIMITIVE_ARRAYS = ("weight_mean", "weight_cov", "observation_noise")
_DEMONSTRATED_ARRAYS = ("demonstrated_weight_mean", "demonstrated_weight_cov")
_PRIMITIVE_SETTINGS = ("n_dof", "n_control", "n_sensor", "position_basis", "control_basis", "sensor_basis",
                       "duration", "dt", "velocity")


def _spec(env):
    """The ``EnvSpec`` of an env object (wrapped or not), None for one built without ``gym.make``."""
    spec = getattr(env, "spec", None)
    return getattr(getattr(env, "unwrapped", env), "spec", None) if spec is None else spec


def _env_id(env) -> str | None:
    if isinstance(env, str):
        return env
    spec = _spec(env)
    return None if spec is None else spec.id


def _spec_kwargs(env) -> dict | None:
    """The task arguments an env object was made with (``gym.make``'s, from its spec; ``render_mode``
    left out, it is not part of the task), or None for an env built without ``gym.make``."""
    spec = _spec(env)
    if spec is None:
        return None
    return {k: v for k, v in dict(spec.kwargs or {}).items() if k != "render_mode"}


def _as_json(d) -> object:
    """``d`` as it reads back from a policy file's JSON (tuples become lists, numpy scalars numbers)."""
    return json.loads(json.dumps(dict(d), default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


#: metadata keys that the policy file's own fields use; user metadata may not set them
_RESERVED_METADATA = ("format", "format_version", "task", "env_version", "env_kwargs", "n_dof", "duration", "basis",
                      "controller", "primitives", "context")


class ProMPPolicy:
    """A ProMP executed by one of the thesis' stochastic feedback controllers.

    :param promp: the trajectory distribution: a :class:`~promp_gym.core.promp.ProMP` for
        ``controller="model_based"`` (or a :class:`~promp_gym.core.promp.ContextualProMP` on a
        goal-conditioned task, or a blend from :func:`promp_gym.blend`, which runs but cannot be saved), a :class:`~promp_gym.control.model_free.ModelFreeProMP`
        for ``"model_free"``, a list of them (one per primitive) for ``"mixture"``.
    :param env: the task's environment (wrapped or not) or its ID; it supplies the plant
        model (``dynamics_model()``, model-based only), the horizon, the control step and how
        states (and sensor readings) are read from observations.
    :param controller: ``"model_based"`` (Sec. 2.4.4; the default), ``"model_free"``
        (:class:`~promp_gym.control.model_free.ModelFreeController`, Sec. 3.3) or ``"mixture"``
        (:class:`~promp_gym.control.mixture.PrimitiveMixture`, Sec. 3.3.7).
    :param seed: seed of the controller's noise generator.
    :param controller_kwargs: passed to the controller (e.g. ``regularization``,
        ``discretization``, ``speed``; model-free: ``kp``, ``kd``, ``alpha``, ``beta``, ...;
        mixture: also ``offset_mean``, ``offset_std``, ``n_offsets``, ``memory``).  The
        model-free controllers run with the environment's ``dt`` and ``horizon`` unless given; a
        ``dt`` other than the env's is an error (the controller's clock must step with the env's).
        The movement must last the whole episode: ``speed`` (Eq. 2.5) above ``duration / (horizon
        dt)``, which ends the phase before the episode does, a model-free primitive's ``time_offset``
        (Eq. 3.26) that does the same, and a ``horizon`` shorter than the env's are errors; the
        opposite, a movement the episode ends inside of (a primitive longer than the episode, ``speed``
        below ``duration / (horizon dt)``, a negative ``time_offset``), runs with a ``UserWarning`` naming the
        phase reached: its last part does not run.  Past
        its end a stroke ProMP defines no movement: the controllers hold the phase at 1 and chase
        the end state's velocity with a fixed position, and the actions
        grow by orders of magnitude (the shipped ViaPoint-v0 policy at ``speed=2``; a controller
        built directly still does that).  For a faster movement make the episode shorter (ViaPoint-v0's ``duration``,
        with via-points inside it).
    :param metadata: extra provenance stored by :meth:`save` (not the file's own fields:
        ``task``, ``env_kwargs``, ``basis``, ``controller``, ...).
    :param env_kwargs: the arguments of ``gym.make`` when ``env`` is an ID.  For an env object
        made with ``gym.make`` its own arguments (from its spec) are used and saved; giving
        other ones is an error.
    :param context_dims: contextual policies only (``promp`` a
        :class:`~promp_gym.core.promp.ContextualProMP`): which components of the observation's
        ``desired_goal`` are the context ``s`` (default: all of them).
    :param context_features: contextual policies only: ``"linear"``, ``"quadratic"`` or ``"rbf"``
        (module docstring); ``promp.n_context`` must equal the length of ``phi(s)``.
    :param context_feature_params: ``"rbf"`` only: ``{"low", "high", "n_centres", "width"}``
        (module docstring; :func:`context_feature_params`).

    The model-free controllers count the steps at which their correction controller
    dominated (Eq. 3.23-3.25): :attr:`correction_fraction` (None for the model-based
    controller), cleared by :meth:`reset_statistics`.
    """

    def __init__(self, promp, env, controller: str = "model_based", seed: int | None = None,
                 metadata: dict | None = None, env_kwargs: dict | None = None, *, context_dims=None,
                 context_features: str = "linear", context_feature_params: dict | None = None,
                 **controller_kwargs):
        if controller not in _CONTROLLERS:
            raise ValueError(f"controller must be one of {_CONTROLLERS}, got {controller!r}")
        self.contextual = isinstance(promp, ContextualProMP)
        if controller == "model_based":
            if not isinstance(promp, (ProMP, ContextualProMP, BlendedDistribution)):
                raise TypeError(f"promp must be a ProMP for controller='model_based' (or a ContextualProMP, or a "
                                f"blend from promp_gym.blend), got {type(promp).__name__}")
            primitives = None
        elif controller == "model_free":
            if not isinstance(promp, ModelFreeProMP):
                raise TypeError(f"promp must be a ModelFreeProMP for controller='model_free', got "
                                f"{type(promp).__name__}")
            primitives = [promp]
        else:
            if not isinstance(promp, (list, tuple)) or not promp or \
                    not all(isinstance(p, ModelFreeProMP) for p in promp):
                raise TypeError("promp must be a non-empty list of ModelFreeProMP for controller='mixture', got "
                                f"{type(promp).__name__}")
            promp = list(promp)
            primitives = promp
        self.env_kwargs = dict(env_kwargs or {})
        if isinstance(env, str):
            env = gym.make(env, **self.env_kwargs)
        else:
            made_with = _spec_kwargs(env)
            if made_with is not None:
                # the arguments the given env was made with are the ones the policy runs on (and saves)
                if env_kwargs is not None and _as_json(env_kwargs) != _as_json(made_with):
                    raise ValueError(f"env_kwargs {dict(env_kwargs)!r} differ from the arguments the given env was "
                                     f"made with, {made_with!r}; pass one of the two")
                self.env_kwargs = made_with
        base = getattr(env, "unwrapped", env)
        needed = ("dynamics_model", "state_from_observation", "horizon") if primitives is None else \
            ("state_from_observation", "horizon", "dt")
        for attr in needed:
            if not hasattr(base, attr):
                hint = ""
                if attr == "dynamics_model" and hasattr(base, "state_from_observation"):
                    hint = ("; this task has no linear dynamics model for the model-based controller: use a "
                            "ModelFreeProMP with controller='model_free' (promp-gym fit builds the task's policy)")
                raise TypeError(f"env must be a promp_gym task environment (missing {attr!r}), "
                                f"got {type(base).__name__}{hint}")
        if self.contextual and not (isinstance(base.observation_space, gym.spaces.Dict)
                                    and "desired_goal" in base.observation_space.spaces):
            raise TypeError("a contextual policy (ContextualProMP) needs a goal-conditioned env whose observation "
                            f"is a dict with 'desired_goal', got observation space {base.observation_space}")
        n_dof = promp.n_dof if primitives is None else primitives[0].n_dof
        if base.n_dof != n_dof:
            raise ValueError(f"the ProMP has {n_dof} DoFs but the environment has {base.n_dof}")
        self.promp = promp
        self.primitives = primitives
        self.env_id = _env_id(env)
        self.observation_space = base.observation_space
        self.action_space = base.action_space
        self._state_of = base.state_from_observation
        self._sensor_of = None
        self.controller_name = controller
        self.controller_kwargs = dict(controller_kwargs)
        #: steps of an episode of the env (every task's episode has ``horizon`` steps, fewer if it blows up)
        self.episode_steps = int(base.horizon)
        # a movement cut by the episode's end is said once the policy is built (after the errors below)
        cut = _check_movement_spans_episode([promp] if primitives is None else primitives, self.controller_kwargs,
                                            base)
        self.context_dims = None
        self.context_features = None
        self.context_feature_params = None
        if self.contextual:
            self._init_context(base, context_dims, context_features, context_feature_params)
            self._dynamics, self._horizon = base.dynamics_model(), base.horizon
            self.controller = None
            # one controller per context, the most recently used ones kept (see _contextual_act)
            self._controllers: OrderedDict = OrderedDict()
            # the controllers are built per episode: their settings are checked now, not at the first predict
            accepted = _controller_settings("model_based")
            unknown = sorted(set(self.controller_kwargs) - accepted)
            if unknown:
                raise TypeError(f"controller settings {unknown} are not arguments of ModelBasedController "
                                f"({', '.join(sorted(accepted))})")
        elif context_dims is not None or context_features != "linear" or context_feature_params is not None:
            raise ValueError("context_dims, context_features and context_feature_params are for a ContextualProMP "
                             "only; promp is a "
                             f"{type(promp).__name__}")
        if self.contextual:
            pass  # per-context controllers, built in predict from the observation's context
        elif primitives is None:
            self.controller = make_controller("model_based", promp, controller_kwargs, horizon=base.horizon,
                                              dynamics=base.dynamics_model())
        else:
            n_sensor = primitives[0].n_sensor
            if n_sensor:
                if not hasattr(base, "sensor_from_observation"):
                    raise TypeError(f"the ProMP models {n_sensor} sensor channels but the environment "
                                    f"{type(base).__name__} has no sensor_from_observation")
                env_sensors = getattr(base, "sensor_dim", None)
                if env_sensors is not None and env_sensors != n_sensor:
                    raise ValueError(f"the ProMP models {n_sensor} sensor channels but the environment has "
                                     f"{env_sensors}")
                self._sensor_of = base.sensor_from_observation
            if primitives[0].n_control != base.action_space.shape[0]:
                raise ValueError(f"the ProMP has {primitives[0].n_control} controls but the environment's action "
                                 f"space has {base.action_space.shape[0]}")
            self.controller = make_controller(controller, promp, controller_kwargs, horizon=base.horizon, dt=base.dt)
        self.metadata = dict(metadata or {})
        self.rng = np.random.default_rng(check_seed(seed, allow_none=True))
        if cut:
            warnings.warn(cut, UserWarning, stacklevel=2)

    def _init_context(self, base, context_dims, context_features, params) -> None:
        space = self.observation_space
        goal_dim = int(np.prod(space["desired_goal"].shape))
        if context_dims is None:
            dims = tuple(range(goal_dim))
        else:
            raw = np.atleast_1d(np.asarray(context_dims))
            # integer indices only: [True] was index 1 (a mask read as an index), "1" was taken
            dims = tuple(int(d) for d in raw) if raw.dtype.kind in "iu" and raw.ndim == 1 else ()
            if not dims or len(set(dims)) != len(dims) or min(dims) < 0 or max(dims) >= goal_dim:
                raise ValueError(f"context_dims must be distinct indices into desired_goal (length {goal_dim}), "
                                 f"got {context_dims!r}")
        params = context_feature_params(context_features, len(dims), params)
        need = n_context_features(len(dims), context_features, params)
        if self.promp.n_context != need:
            raise ValueError(f"the ContextualProMP has {self.promp.n_context} context inputs, but {len(dims)} context "
                             f"dims with context_features={context_features!r} give {need}")
        self.context_dims = dims
        self.context_features = context_features
        self.context_feature_params = params

    def context_from_observation(self, observation) -> np.ndarray:
        """The context ``s``: ``desired_goal[..., context_dims]`` of a (batched) dict observation."""
        if not self.contextual:
            raise ValueError("this policy is not contextual (its promp is a ProMP, not a ContextualProMP)")
        if not isinstance(observation, dict) or "desired_goal" not in observation:
            raise ValueError("observation must be a dict with 'desired_goal' (a GoalEnv observation), got "
                             f"{type(observation).__name__}")
        return np.asarray(observation["desired_goal"], dtype=float)[..., list(self.context_dims)]

    def promp_for_context(self, context) -> ProMP:
        """The primitive executed for context ``s``: ``N(O phi(s) + o, Sigma_w)`` (Eq. 2.23)."""
        if not self.contextual:
            raise ValueError("this policy is not contextual (its promp is a ProMP, not a ContextualProMP)")
        s = np.asarray(context, dtype=float).reshape(-1)
        if s.shape != (len(self.context_dims),) or not np.all(np.isfinite(s)):
            raise ValueError(f"context must be {len(self.context_dims)} finite numbers, got {context!r}")
        return self.promp.promp(context_feature_vector(s, self.context_features, self.context_feature_params))

    def seed(self, seed: int | None) -> None:
        """Reseed the controller's noise (a non-negative integer, or ``None`` for fresh entropy)."""
        self.rng = np.random.default_rng(check_seed(seed, allow_none=True))

    # -------------------------------------------------------------- statistics
    @property
    def correction_fraction(self) -> float | None:
        """Fraction of the (environment, step) pairs since :meth:`reset_statistics` at which the
        correction controller dominated (model-free controllers; None for the model-based one)."""
        return getattr(self.controller, "correction_fraction", None)

    def reset_statistics(self) -> None:
        """Clear the controller's correction statistics (no-op for the model-based controller)."""
        ctl = self.controller
        if isinstance(ctl, ModelFreeController):
            ctl.reset_statistics()
        elif isinstance(ctl, PrimitiveMixture):
            ctl.correction_steps = ctl.total_steps = 0

    # ----------------------------------------------------------------- predict
    def observable_state(self, observation) -> np.ndarray:
        """What the controller sees: ``[q, qdot]``, and for model-free ProMPs with sensors ``[q, qdot, s]``."""
        y = self._state_of(observation)
        if self._sensor_of is not None:
            y = np.concatenate([y, self._sensor_of(observation)], axis=-1)
        return y

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        """Actions for (batched) observations; see the module docstring for ``state``.

        Where ``episode_start`` is true (or ``state`` is None) the time index restarts at 0,
        which also clears that environment's history in a mixture of primitives.

        :return: ``(actions, state)``; actions ``(n_envs, act_dim)`` for batched input,
            ``(act_dim,)`` for a single observation.
        """
        if isinstance(observation, dict):
            obs, single = self._dict_observation(observation)
            n = obs["observation"].shape[0]
        else:
            if isinstance(self.observation_space, gym.spaces.Dict):
                raise ValueError(f"observation must be a dict with keys {sorted(self.observation_space.spaces)} "
                                 f"(the env's Dict observation space), got {type(observation).__name__}")
            obs = np.asarray(observation, dtype=float)
            obs_dim = self.observation_space.shape[0]
            if obs.shape[-1:] != (obs_dim,) or obs.ndim > 2:
                raise ValueError(f"observation must have shape ({obs_dim},) or (n_envs, {obs_dim}), got {obs.shape}")
            single = obs.ndim == 1
            obs = np.atleast_2d(obs)
            n = obs.shape[0]
        if state is None:
            t = np.zeros(n, dtype=int)
        else:
            raw = np.asarray(state[0] if isinstance(state, tuple) else state)
            if raw.dtype.kind not in "iu" or np.any(raw < 0):
                raise ValueError(f"state must hold non-negative integer time indices (the state predict returned), "
                                 f"got {raw.tolist() if raw.size <= 8 else raw.dtype}")
            t = raw.astype(int).reshape(-1)
            if t.shape != (n,):
                raise ValueError(f"state must hold one time index per environment ({n}), got shape {t.shape}")
        if not isinstance(deterministic, (bool, np.bool_)):
            raise TypeError(f"deterministic must be True or False, got {deterministic!r}")
        if episode_start is not None:
            raw_start = np.asarray(episode_start)
            if raw_start.dtype.kind not in "biu" or (raw_start.dtype.kind in "iu"
                                                     and not np.isin(raw_start, (0, 1)).all()):
                raise ValueError(f"episode_start must be booleans (or 0/1) per environment, got {episode_start!r}")
            start = raw_start.astype(bool).reshape(-1)
            if start.shape != (n,):
                raise ValueError(f"episode_start must have shape ({n},), got {start.shape}")
            t = np.where(start, 0, t)
        late = t > self.episode_steps
        if np.any(late):
            # t == episode_steps is the terminal observation (gymnasium's next-step autoreset hands it over
            # before the reset); past it a new episode ran on the last episode's clock
            raise ValueError(f"time index {int(t[late][0])} in state (environment(s) {np.flatnonzero(late).tolist()}) "
                             f"is past the end of an episode ({self.episode_steps} steps): a new episode began "
                             "without episode_start; pass the done flags as episode_start (with gymnasium's "
                             "default next-step autoreset, one step late: see ProMPPolicy's docstring) or "
                             "state=None after a reset")
        y = self.observable_state(obs)
        bad = ~np.all(np.isfinite(y), axis=1)
        if np.any(bad):
            raise ValueError(f"observation holds non-finite values in the state the controller reads "
                             f"(environment(s) {np.flatnonzero(bad).tolist()}): {y[bad][0].tolist()}")
        mixture = self.controller_name == "mixture"
        if mixture:
            self._restore_mixture_history(state, t)
        if self.contextual:
            actions = self._contextual_act(obs, y, t, deterministic)
        else:
            actions = self.controller.act(y, t, self.rng, deterministic=deterministic)
        actions = np.asarray(actions, dtype=self.action_space.dtype)
        if mixture:
            return (actions[0] if single else actions), (t + 1, self.controller._scores.copy())
        return (actions[0] if single else actions), (t + 1,)

    def _restore_mixture_history(self, state, t) -> None:
        """Put the history scores a mixture policy's ``state`` carries back into its controller.

        The mixture picks its primitive from the accumulated likelihood of each episode's observed
        states (Eq. 3.29, :class:`~promp_gym.control.mixture.PrimitiveMixture`), so that history is
        part of the recurrent state: ``(t, scores)``, ``scores`` ``(n_envs, primitives, offsets)``.
        Kept inside the controller, two rollouts that shared the policy, each with its own
        ``state``, mixed their histories (a probe's two interleaved BoxPushing-v1 episodes: actions
        up to 31.7 off a solo run).  Rows at ``t == 0`` start a new history.
        """
        ctrl = self.controller
        scores = state[1] if isinstance(state, tuple) and len(state) > 1 else None
        if scores is None:
            if np.any(t > 0):
                raise ValueError("state holds time indices but not the mixture's history scores: pass back the "
                                 "whole state predict returned, (t, scores), or state=None for new episodes")
            ctrl._scores = None
            return
        want = (t.shape[0], ctrl.n_primitives, ctrl.offsets.shape[1])
        scores = np.array(scores, dtype=float)
        if scores.shape != want or np.isnan(scores).any():
            raise ValueError(f"state[1] must be the mixture's history scores of shape {want} (the state predict "
                             f"returned), got shape {scores.shape}")
        ctrl._scores = scores

    def _dict_observation(self, observation):
        space = self.observation_space
        if not isinstance(space, gym.spaces.Dict):
            raise ValueError(f"observation must be an array for the observation space {space}, got a dict")
        missing = sorted(set(space.spaces) - set(observation))
        if missing:
            raise ValueError(f"observation dict lacks the keys {missing} of the env's observation space")
        obs = {k: np.asarray(observation[k], dtype=float) for k in space.spaces}
        shape = space["observation"].shape
        first = obs["observation"]
        if first.shape[-len(shape):] != shape or first.ndim > len(shape) + 1:
            raise ValueError(f"observation['observation'] must have shape {shape} or (n_envs, *{shape}), got "
                             f"{first.shape}")
        single = first.ndim == len(shape)
        out = {}
        for k, v in obs.items():
            want = space[k].shape
            v = v[None] if single else v
            if v.shape != (first.shape[0] if not single else 1, *want):
                raise ValueError(f"observation[{k!r}] must have shape {want} per environment, so "
                                 f"{(first.shape[0], *want) if not single else want} like observation['observation'] "
                                 f"({first.shape}), got {obs[k].shape}")
            out[k] = v
        return out, single

    def _contextual_act(self, obs, y, t, deterministic):
        """Each row acts with the controller of its observation's context.

        A controller is built from ``N(O phi(s) + o, Sigma_w)`` the first time its context is seen
        and kept while it is among the ``max(4, 2 n_envs)`` most recently used (a hockey controller
        holds about 8 MB of gains).  So the actions depend on the observation and the time index
        only: a controller cached per environment index let two rollouts that share the policy,
        each with its own ``state``, run each other's conditioned primitive (a probe's two
        interleaved Hockey-v0 episodes: actions up to 31.6 off a solo run).
        """
        n = y.shape[0]
        ctx = self.context_from_observation(obs)
        out = []
        for i in range(n):
            key = tuple(float(v) for v in np.ravel(ctx[i]))
            ctrl = self._controllers.get(key)
            if ctrl is None:
                ctrl = self._controllers[key] = make_controller("model_based", self.promp_for_context(ctx[i]),
                                                                self.controller_kwargs, horizon=self._horizon,
                                                                dynamics=self._dynamics)
            self._controllers.move_to_end(key)
            out.append(np.asarray(ctrl.act(y[i], int(t[i]), self.rng, deterministic=deterministic)))
        while len(self._controllers) > max(4, 2 * n):
            self._controllers.popitem(last=False)      # the least recently used; this call's n stay
        return np.stack(out)

    # --------------------------------------------------------------- save/load
    def _context_metadata(self) -> dict:
        """The ``"context"`` metadata entry (``"params"`` only for features that have them)."""
        out = {"dims": list(self.context_dims), "features": self.context_features}
        if self.context_feature_params is not None:
            out["params"] = dict(self.context_feature_params)
        return out

    def save(self, path: str, metadata: dict | None = None) -> None:
        """Write the policy atomically (temporary file, then rename).

        A blended policy (``promp`` from :func:`promp_gym.blend`) cannot be saved: its activations
        are a Python function, which the pickle-free file format does not store.
        """
        if isinstance(self.promp, BlendedDistribution):
            raise TypeError("a blended policy cannot be saved: its activations are a Python function, which the "
                            "pickle-free policy format does not store; save the blended primitives' policies and "
                            "rebuild the blend with promp_gym.blend after loading them")
        meta = {**self.metadata, **(metadata or {})}
        clash = sorted(k for k in meta if k in _RESERVED_METADATA)
        if clash:
            raise ValueError(f"metadata must not set the policy file's own fields {clash}: they are written from the "
                             f"policy itself (task {self.env_id!r}, its env_kwargs, basis and controller)")
        # named here: json.dumps of the whole file says neither the entry nor the fix
        for what, entries in (("metadata", meta), ("the controller setting", _jsonable(self.controller_kwargs)),
                              ("the env argument", _jsonable(self.env_kwargs))):
            for key, value in entries.items():
                try:
                    json.dumps(value)
                except (TypeError, ValueError) as exc:
                    raise TypeError(f"{what} {key!r} cannot be written to the policy file's JSON ({exc}); give "
                                    f"plain numbers, strings, lists and dicts (numpy values: .item() or .tolist())"
                                    ) from None
        if self.contextual:
            body = {"format": _FORMAT, "format_version": _CONTEXT_FORMAT_VERSION, "task": self.env_id,
                    "env_version": (self.env_id or "-v?").rsplit("-", 1)[-1], "env_kwargs": _jsonable(self.env_kwargs),
                    "n_dof": self.promp.n_dof, "duration": self.promp.duration, "basis": self.promp.basis.config(),
                    "context": self._context_metadata(),
                    "controller": {"name": self.controller_name, **_jsonable(self.controller_kwargs)}, **meta}
            atomic_save_npz(path, {"context_gain": self.promp.gain, "context_offset": self.promp.offset,
                                   "weight_cov": self.promp.weight_cov, "metadata": np.array(json.dumps(body))})
            return
        head = {"format": _FORMAT, "format_version": 1 if self.primitives is None else 2,
                "task": self.env_id, "env_version": (self.env_id or "-v?").rsplit("-", 1)[-1],
                "env_kwargs": _jsonable(self.env_kwargs)}
        ctrl = {"controller": {"name": self.controller_name, **_jsonable(self.controller_kwargs)}}
        if self.primitives is None:
            body = {**head, "n_dof": self.promp.n_dof, "duration": self.promp.duration,
                    "basis": self.promp.basis.config(), **ctrl, **meta}
            atomic_save_npz(path, {"weight_mean": self.promp.weight_mean, "weight_cov": self.promp.weight_cov,
                                   "metadata": np.array(json.dumps(body))})
            return
        arrays, configs = {}, []
        for j, prim in enumerate(self.primitives):
            d = prim.to_dict()
            configs.append({k: d[k] for k in _PRIMITIVE_SETTINGS})
            for name in _PRIMITIVE_ARRAYS + _DEMONSTRATED_ARRAYS:
                if name in d:
                    arrays[f"p{j}_{name}"] = np.asarray(d[name], dtype=float)
        body = {**head, "n_dof": self.primitives[0].n_dof, "primitives": configs, **ctrl, **meta}
        arrays["metadata"] = np.array(json.dumps(body))
        atomic_save_npz(path, arrays)

    @staticmethod
    def read_metadata(path: str) -> dict:
        """The JSON metadata of a policy file (validated like :meth:`load`)."""
        return _read(path)[0]

    @classmethod
    def load(cls, path: str, env=None, seed: int | None = None) -> "ProMPPolicy":
        """Load a policy file.

        :param env: the environment (or its ID) to run in (default: ``gym.make`` of the stored
            task with its stored arguments).  Raises ``ValueError`` if it is another task.  An env
            object runs with its own arguments: made by ``gym.make`` with other arguments than the
            file's ``env_kwargs``, it warns (the policy then runs, and would save, the env's); built
            without ``gym.make`` (no spec to read them from), the policy keeps the file's task and
            ``env_kwargs`` for :meth:`save`.
        """
        meta, arrays = _read(path)
        if env is not None:
            eid = _env_id(env)
            if eid is not None and eid != meta.get("task"):
                raise ValueError(f"policy file {path} is for task {meta.get('task')!r}, not {eid!r}")
            if eid is None and meta.get("task"):
                # an env built without gym.make has no ID: compare its class with the task's
                try:
                    task_class = gym.envs.registration.load_env_creator(gym.spec(meta["task"]).entry_point)
                except (gym.error.Error, ImportError, AttributeError, ValueError):
                    task_class = None
                base = getattr(env, "unwrapped", env)
                if isinstance(task_class, type) and not isinstance(base, task_class):
                    raise ValueError(f"policy file {path} is for task {meta['task']!r} ({task_class.__name__}), "
                                     f"not a {type(base).__name__}")
        ctrl = dict(meta.get("controller", {}))
        name = ctrl.pop("name", "model_based")
        if name not in _CONTROLLERS:
            raise ValueError(f"policy file {path} names an unknown controller {name!r} (known: {_CONTROLLERS})")
        context = {}
        if name == "model_based" and "context" in meta:
            promp, context = _contextual_promp(path, meta, arrays)
        elif name == "model_based":
            promp = _model_based_promp(path, meta, arrays)
        else:
            prims = _model_free_primitives(path, meta, arrays)
            if name == "model_free" and len(prims) != 1:
                raise ValueError(f"policy file {path} has {len(prims)} primitives; controller 'model_free' needs 1")
            promp = prims[0] if name == "model_free" else prims
        env_kwargs = meta.get("env_kwargs", {})
        if not isinstance(env_kwargs, dict):
            raise ValueError(f"policy file {path} has incomplete metadata (env_kwargs is {env_kwargs!r}, not a dict)")
        if env is None:
            if not meta.get("task"):
                raise ValueError(f"policy file {path} names no task; pass env=")
            try:
                gym.spec(meta["task"])
            except gym.error.Error as exc:
                known = sorted(e for e in gym.registry if e.startswith("promp_gym/"))
                raise ValueError(f"policy file {path} is for task {meta['task']!r}, which this promp-gym does not "
                                 f"register ({exc}; it has {known}); refit a policy of an older task version "
                                 f"with promp-gym fit") from None
            try:
                env = gym.make(meta["task"], **env_kwargs)
            except TypeError as exc:   # an argument the task does not take
                raise ValueError(f"policy file {path} stores env arguments {env_kwargs!r} that {meta['task']} does "
                                 f"not take ({exc})") from None
        keep = {k: v for k, v in meta.items() if k not in _RESERVED_METADATA}
        # an env object given here runs with its own arguments (ProMPPolicy reads them from its spec)
        given_object = env is not None and not isinstance(env, str)
        unknown = sorted(set(ctrl) - _controller_settings(name))
        if unknown:
            raise ValueError(f"policy file {path} stores controller settings this promp-gym does not know for "
                             f"controller {name!r}: {unknown}")
        policy = cls(promp, env, controller=name, seed=seed, metadata=keep,
                     env_kwargs=None if given_object else env_kwargs, **context, **ctrl)
        if given_object and policy.env_id is None and meta.get("task"):
            # an env built without gym.make names no task: keep the file's, so save() does not lose it
            policy.env_id, policy.env_kwargs = meta["task"], dict(env_kwargs)
        elif given_object and _as_json(policy.env_kwargs) != _as_json(env_kwargs):
            # (the constructor took the env's own arguments from its spec)
            warnings.warn(f"policy file {path} was saved with env_kwargs {env_kwargs!r}; the given env was made "
                          f"with {policy.env_kwargs!r}, which the policy now runs (and would save)", UserWarning,
                          stacklevel=2)
        return policy


def _check_movement_spans_episode(distributions, controller_kwargs: dict, base) -> str | None:
    """``ValueError`` when the controller's movement would end before the env's episode does (see
    :class:`ProMPPolicy`'s ``controller_kwargs``): a ``horizon`` setting shorter than the episode, or a
    ``speed`` (with a model-free primitive's positive ``time_offset``) whose phase reaches 1 before the
    last step (periodic primitives have no end).  Returns the warning (None: none) for the opposite
    case, a movement the episode ends inside of (a longer primitive, ``speed`` < 1, a negative offset)."""
    step = controller_kwargs.get("dt")
    env_dt = getattr(base, "dt", None)
    if (step is not None and env_dt is not None and isinstance(step, (int, float, np.integer, np.floating))
            and not np.isclose(float(step), float(env_dt), rtol=1e-9, atol=0.0)):
        # the controller advances its phase by its own dt at every env step: a dt of 5 env steps ran a
        # 100-step episode's movement in 20 steps (the case the speed check refuses)
        raise ValueError(f"dt={step}: the controller would advance {step} s of its movement per env step of "
                         f"{env_dt:g} s; it must step with the env: leave dt out (a faster or slower movement: "
                         "speed)")
    horizon = controller_kwargs.get("horizon")
    if horizon is not None and isinstance(horizon, (int, np.integer)) and int(horizon) < base.horizon:
        raise ValueError(f"horizon={int(horizon)}: the controller would plan {int(horizon)} steps of the env's "
                         f"{base.horizon}-step episode and run the rest on its last step's gains; leave horizon out")
    speed, dt = controller_kwargs.get("speed", 1.0), getattr(base, "dt", None)
    if dt is None or not isinstance(speed, (int, float, np.integer, np.floating)) or not speed > 0:
        return None   # the controller checks its own settings
    speed, dt = float(speed), float(dt)
    episode = base.horizon * dt   # seconds
    # a model-free primitive's time offset (Eq. 3.26, seconds) starts the phase at b / duration: it ends
    # at speed * t * dt + b = duration (a negative offset holds the start; the controller checks the type)
    offset = controller_kwargs.get("time_offset", 0.0)
    offset = float(offset) if isinstance(offset, (int, float, np.integer, np.floating)) and np.isfinite(offset) \
        and not isinstance(offset, bool) else 0.0
    cut = None
    for dist in distributions:
        # a ProMP's basis, a ModelFreeProMP's position basis (model-free primitives are strokes)
        basis = getattr(dist, "basis", getattr(dist, "position_basis", None))
        duration = getattr(dist, "duration", None)
        if basis is None or duration is None or getattr(basis, "periodic", False):
            continue
        end = speed * episode + offset   # seconds of the movement reached at the episode's end
        if end < float(duration) * (1 - 1e-9) and cut is None:
            # the episode ends inside the movement: its last part (via-points, the end state) never runs.  A
            # warning, not an error: a slowed or delayed movement cut by the episode can be what is wanted
            cut = (f"the {duration:g}-s movement at speed={speed:g}" + (f" with time_offset={offset:g}" if offset else "")
                   + f" is at phase {max(end, 0.0) / float(duration):.3g} when the env's {base.horizon}-step episode "
                   f"({episode:g} s) ends: the rest of it does not run.  For the whole movement use "
                   f"speed={(float(duration) - offset) / episode:g}"
                   + ("" if offset else f", a primitive of {episode:g} s (fitted on this episode length)")
                   + " or an episode as long as the movement")
        # a negative offset holds the start for -offset / speed seconds, so a faster movement can still end
        # inside the episode (max(offset, 0) here refused speed 1.5 with time_offset -0.5 s on a 1-s
        # primitive and a 1-s episode, which ends at phase 1 on the last step)
        if end > float(duration) * (1 + 1e-9):
            if offset > 0:
                raise ValueError(f"time_offset={offset:g}: the {duration:g}-s movement started {offset:g} s in "
                                 f"would end at step {int(np.floor((duration - offset) / (speed * dt) + 1e-9))} of "
                                 f"the env's {base.horizon}-step episode ({episode:g} s) at speed={speed:g}, and a "
                                 "stroke primitive defines no movement after its end; use time_offset <= "
                                 f"{max(duration - speed * episode, 0.0):g}")
            with_offset = f" with time_offset={offset:g}" if offset else ""
            raise ValueError(f"speed={speed}{with_offset}: the {duration:g}-s movement would end at step "
                             f"{int(np.floor((duration - offset) / (speed * dt) + 1e-9))} of the env's "
                             f"{base.horizon}-step episode ({episode:g} s), and a stroke primitive defines no "
                             f"movement after its end; use speed <= {(duration - offset) / episode:g} or an "
                             f"episode of {(duration - offset) / speed:g} s")
    return cut


def make_controller(kind: str, promp, controller_kwargs: dict, *, horizon: int, dt: float | None = None,
                    dynamics=None):
    """The controller a :class:`ProMPPolicy` of ``kind`` runs: its ``controller_kwargs`` over the env's
    ``horizon`` (a setting may override it) and, for the model-free kinds, the env's ``dt``;
    ``dynamics`` is the model-based controller's plant."""
    if kind == "model_based":
        return ModelBasedController(promp, dynamics, **{"horizon": horizon, **controller_kwargs})
    cls = ModelFreeController if kind == "model_free" else PrimitiveMixture
    return cls(promp, **{"dt": float(dt), "horizon": int(horizon), **controller_kwargs})


def _controller_settings(name: str) -> set:
    """The keyword arguments the controller ``name`` takes (what a policy file's ``controller`` may store)."""
    import inspect

    classes = {"model_based": [ModelBasedController], "model_free": [ModelFreeController],
               "mixture": [PrimitiveMixture, ModelFreeController]}[name]
    names = set()
    for c in classes:
        names |= {p.name for p in inspect.signature(c.__init__).parameters.values()
                  if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    return names - {"self", "distribution", "promp", "primitives", "dynamics"}


def _check_covariance(path, name: str, cov: np.ndarray) -> None:
    """A stored covariance must be symmetric positive semi-definite (to rounding); the error names the file."""
    try:
        check_psd(cov, name)
    except ValueError as exc:
        raise ValueError(f"policy file {path}: {exc}; the file is corrupted or was not written by promp-gym") from None


def _model_based_promp(path, meta, arrays) -> ProMP:
    missing = sorted({"weight_mean", "weight_cov"} - set(arrays))
    if missing:
        raise ValueError(f"{path} is not a promp-gym policy file (missing {missing})")
    mean, cov = arrays["weight_mean"], arrays["weight_cov"]
    try:
        basis = basis_from_config(meta["basis"])
        n_dof = header_number(path, "policy file", meta, "n_dof", integer=True)
        duration = header_number(path, "policy file", meta, "duration", integer=False)
        dim = n_dof * basis.n_basis
        if mean.shape != (dim,) or cov.shape != (dim, dim):
            raise ValueError(f"policy file {path} has weights of shape {mean.shape} / {cov.shape}, expected "
                             f"({dim},) / ({dim}, {dim}) for {meta['n_dof']} DoFs x {basis.n_basis} basis functions")
        _check_covariance(path, "weight_cov", cov)
        return ProMP(basis, n_dof, mean, cov, duration)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"policy file {path} has incomplete metadata ({exc!r})") from None


def _contextual_promp(path, meta, arrays):
    missing = sorted(set(_CONTEXT_ARRAYS) - set(arrays))
    if missing:
        raise ValueError(f"{path} is not a contextual promp-gym policy file (missing {missing})")
    gain, offset, cov = (arrays[k] for k in _CONTEXT_ARRAYS)
    try:
        basis = basis_from_config(meta["basis"])
        n_dof = header_number(path, "policy file", meta, "n_dof", integer=True)
        duration = header_number(path, "policy file", meta, "duration", integer=False)
        dim = n_dof * basis.n_basis
        ctx = meta["context"]
        dims = ctx["dims"]
        if not isinstance(dims, list) or not all(isinstance(d, int) and not isinstance(d, bool) for d in dims):
            # (int() turned a dims entry of 0.5 into 0, which the constructor would have refused)
            raise ValueError(f"policy file {path} stores context dims {dims!r}, not a list of integer indices; the "
                             "file is corrupted or was not written by promp-gym")
        if not isinstance(ctx["features"], str):
            raise ValueError(f"policy file {path} stores context features {ctx['features']!r}, not a name")
        context = {"context_dims": tuple(dims), "context_features": ctx["features"],
                   "context_feature_params": ctx.get("params")}
        if gain.ndim != 2 or gain.shape[0] != dim or offset.shape != (dim,) or cov.shape != (dim, dim):
            raise ValueError(f"policy file {path} has context map / covariance of shapes {gain.shape}, {offset.shape}, "
                             f"{cov.shape}, expected ({dim}, n), ({dim},), ({dim}, {dim}) for {meta['n_dof']} DoFs x "
                             f"{basis.n_basis} basis functions")
        _check_covariance(path, "the conditioned weight covariance", cov)
        return ContextualProMP(basis, n_dof, gain, offset, cov, duration), context
    except (KeyError, TypeError) as exc:
        raise ValueError(f"policy file {path} has incomplete metadata ({exc!r})") from None


def _model_free_primitives(path, meta, arrays) -> list:
    configs = meta.get("primitives")
    if not isinstance(configs, list) or not configs:
        raise ValueError(f"policy file {path} has incomplete metadata (no 'primitives' list for a model-free "
                         "controller)")
    prims = []
    for j, cfg in enumerate(configs):
        need = [f"p{j}_{k}" for k in _PRIMITIVE_ARRAYS]
        missing = [k for k in need if k not in arrays]
        if missing:
            raise ValueError(f"policy file {path} is incomplete: primitive {j} lacks the arrays {missing}")
        if not isinstance(cfg, dict):
            raise ValueError(f"policy file {path} has incomplete metadata (primitive {j} is {cfg!r})")
        d = dict(cfg, **{k: arrays[f"p{j}_{k}"] for k in _PRIMITIVE_ARRAYS + _DEMONSTRATED_ARRAYS
                         if f"p{j}_{k}" in arrays})
        _check_covariance(path, f"primitive {j}'s weight_cov", d["weight_cov"])
        try:
            prims.append(ModelFreeProMP.from_dict(d))
        except (ValueError, TypeError, KeyError) as exc:
            raise ValueError(f"policy file {path}: primitive {j} does not fit its settings ({exc})") from None
    extra = sorted(k for k in arrays if k.startswith("p") and k.split("_", 1)[0][1:].isdigit()
                   and int(k.split("_", 1)[0][1:]) >= len(configs))
    if extra:
        raise ValueError(f"policy file {path} holds arrays of more primitives than its metadata lists "
                         f"({len(configs)}): {extra[:4]}{' ...' if len(extra) > 4 else ''}; the file is corrupted")
    return prims


def _jsonable(d: dict) -> dict:
    """Settings as the policy file's JSON holds them: numpy arrays and scalars, tuples and lists, nested
    to any depth (a mixture's ``offsets`` are a list of arrays), become lists and numbers."""
    def plain(v):
        if isinstance(v, (np.ndarray, np.generic)):
            return v.tolist()
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return {k: plain(v) for k, v in d.items()}


def _read(path):
    """``(metadata, arrays)`` of a policy file; ``ValueError`` for truncated or foreign files."""
    try:
        with open_npz(path) as data:
            keys = set(data.files)
            if "metadata" not in keys:
                need = ["metadata"] + [k for k in ("weight_mean", "weight_cov") if k not in keys]
                raise ValueError(f"{path} is not a promp-gym policy file (missing {sorted(need)})")
            meta = json.loads(str(data["metadata"]))
            # the format first: another promp-gym file (demonstrations, a checkpoint) holds arrays that are no weights
            if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                found = meta.get("format") if isinstance(meta, dict) else None
                raise ValueError(f"{path} is not a promp-gym policy file (format {found!r})")
            raw = {k: data[k] for k in sorted(keys - {"metadata"})}
            for k, a in raw.items():
                if a.dtype.kind not in "fiu":   # bool, complex or text would be cast without a word
                    raise ValueError(f"policy file {path} holds {k} as {a.dtype} values, not real numbers; the "
                                     f"file is corrupted or was not written by promp-gym")
            arrays = {k: np.array(a, dtype=float) for k, a in raw.items()}
    except FileNotFoundError:
        raise
    except ARCHIVE_ERRORS as exc:
        raise ValueError(f"cannot read policy file {path}: truncated or not a promp-gym policy "
                         f"({type(exc).__name__}: {exc})") from None
    except ValueError as exc:
        if "promp-gym policy" in str(exc):
            raise
        raise ValueError(f"cannot read policy file {path}: truncated or corrupted ({npz_problem(path) or exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
        raise ValueError(f"{path} is not a promp-gym policy file (format {meta.get('format') if isinstance(meta, dict) else None!r})")
    if meta.get("task") is not None and not isinstance(meta.get("task"), str):
        raise ValueError(f"policy file {path} names its task as {meta.get('task')!r}, not an env ID string")
    env_version = (meta.get("task") or "-v?").rsplit("-", 1)[-1]
    if meta.get("env_version") != env_version:
        # (written from the task ID by every release; a file whose two disagree was edited or damaged)
        raise ValueError(f"policy file {path} stores env_version {meta.get('env_version')!r} for task "
                         f"{meta.get('task')!r}, whose version is {env_version!r}; the file is corrupted or was not "
                         "written by promp-gym")
    version = meta.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        # (a missing version read as -1 and passed, 2.5 as 2, True as 1)
        raise ValueError(f"{path} has an unreadable policy format version {version!r} (the files hold an integer: "
                         f"1 model-based, 2 model-free or mixture, 3 contextual)")
    contextual_file = version == _CONTEXT_FORMAT_VERSION and "context" in meta
    if version > _FORMAT_VERSION and not contextual_file:
        raise ValueError(f"{path} has policy format version {meta.get('format_version')}, this promp-gym reads "
                         f"<= {_FORMAT_VERSION} ({_CONTEXT_FORMAT_VERSION} for contextual policies); upgrade promp-gym")
    ctrl = meta.get("controller", {})
    if not isinstance(ctrl, dict):
        raise ValueError(f"policy file {path} has incomplete metadata (controller is {ctrl!r}, not a dict of "
                         f"settings)")
    expected = (_CONTEXT_FORMAT_VERSION if "context" in meta
                else 1 if ctrl.get("name", "model_based") == "model_based" else _FORMAT_VERSION)
    if version != expected:
        raise ValueError(f"{path} has policy format version {version}, but a "
                         f"{'contextual' if 'context' in meta else ctrl.get('name', 'model_based')!s} policy is written "
                         f"as version {expected}: the file is corrupted or was not written by promp-gym")
    if ctrl.get("name", "model_based") == "model_based" and "context" not in meta:
        missing = sorted({"weight_mean", "weight_cov"} - set(arrays))
        if missing:
            raise ValueError(f"{path} is not a promp-gym policy file (missing {missing})")
    for k, a in arrays.items():
        if not np.all(np.isfinite(a)):
            raise ValueError(f"policy file {path} holds non-finite weights ({k})")
    return meta, arrays
