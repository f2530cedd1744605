"""Episodic weight-space view of a task: one step of this env is one whole episode of the task.

The thesis' outlook (Sec. 5.2, "Improving the Control Policy with Reinforcement Learning")
starts RL from the demonstrated trajectory distribution.  :class:`EpisodicWeightSpace`
makes that an ordinary Gymnasium environment: the action chooses the mean weight vector
of the primitive in *whitened* coordinates around the imitation distribution,

    w = mu_w + L (action_scale * a),        L L^T = Sigma_w (Cholesky),

so ``a = 0`` is the demonstrated mean and ``a ~ N(0, I / action_scale^2)`` a draw from
the demonstrations; the task episode is then run by the policy's controller reproducing
``N(w, Sigma_w)``: the new mean with the demonstrated feedback structure and spread.  The
controller is the policy's: the model-based stochastic feedback controller of Sec. 2.4.4, or
the model-free controller of Sec. 3.3 (Eq. 3.18-3.25), whose ProMP is over
``[q, qdot, s, u]``; a step in the whitened weights then moves the state and the action
weights together, along the directions in which the demonstrations varied.

Model-free decision: the moved distribution ``N(w, Sigma_w)`` is what the candidate policy
*is*, so its correction controller (Eq. 3.23-3.25) measures "outside the distribution"
against it, not against the demonstrations before the move (``ModelFreeController``'s
``reference="demonstrated"`` then means the moved ProMP, whose
:attr:`~promp_gym.control.model_free.ModelFreeProMP.demonstrated` is itself).  Reason: a saved
refined policy is that moved ProMP and nothing else, so training scores exactly the policy
it saves; measured against the old demonstrations, a mean moved by more than the switching
distance (a Mahalanobis distance of 4, ``ModelFreeController``) would be "outside" at some steps by
construction, and the PD term would take over there from the learned feedback.  It is not a
parameter: a policy file stores one ``ModelFreeProMP``, so a refined policy measured against
another distribution could not be saved as what was trained.  A caveat:
a mean moved far from the demonstrations is a linear combination of demonstrated state-action
trajectories, which a non-linear plant need not follow; on the quad-link task refined for a moved
via-point (README: seeds 100000-500000, means 12-25 whitened units away) the correction dominated
11-23 % of the steps instead of 2-4 %.

A mixture of model-free primitives (Sec. 3.3.7, ``controller="mixture"``, box pushing) is searched
as one vector: the primitives' weights stacked, whitened with the block-diagonal covariance (the
primitives are fitted independently; :func:`weight_distribution`), so a step moves every primitive
along its own demonstrated directions, and the episode is run by the policy's
:class:`~promp_gym.control.mixture.PrimitiveMixture` over the moved primitives.  As above, the
moved primitives are their own references: the online selection (Eq. 3.29) scores the observed
history under the primitives that are executed and saved.  With ``n_components`` the leading
eigenpairs of the block-diagonal covariance are those of all blocks ranked together, so the
directions go to the primitives whose demonstrations varied most.

The reward is the episode's return, ``info`` carries ``is_success`` and the task's
final-step metrics.  This is the "PPO on weights" set-up of Otto et al. (2022,
"Deep black-box reinforcement learning with movement primitives", CoRL) and the search
space of the episodic optimisers in :mod:`promp_gym.rl.optimizers`.

Contextual tasks (goal-conditioned envs run by a contextual policy, whose primitive is a
:class:`~promp_gym.core.promp.ContextualProMP`, Eq. 2.23): the whitening is around the
*conditioned* mean of the episode's context ``s`` (read from the observation's
``desired_goal`` at reset),

    w = O phi(s) + o + B (action_scale * a),

the observation of this env is ``s``, and ``a = 0`` reproduces the conditioned ProMP.  This is the
lower level of contextual policy search (Kupcsik et al. 2013; Deisenroth, Neumann & Peters 2013,
Sec. 2.4.2): an upper-level policy ``a = pi(s)`` (:class:`~promp_gym.rl.optimizers.ContextualREPS`)
chooses the offset per context.

``n_components`` restricts the search to the leading principal directions of ``Sigma_w``:
``B = U_r diag(sqrt(lambda_r))`` (the ``r`` largest eigenpairs) instead of the Cholesky factor
``L``.  A covariance fitted from ``N`` demonstrations has rank ``N - 1`` (``N - 1 - n_context`` for
a contextual fit); the other directions carry only the fit's prior (``1e-7`` per weight for the
hockey fits, against ``1e-4``-``4e-3`` in the demonstrated directions), so an optimiser in the full
space spends its samples on directions in which a unit step changes nothing measurable.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..control.model_free import ModelFreeProMP
from ..core.checks import action_vector, is_number, positive
from ..core.learning import nearest_spd
from ..core.promp import ContextualProMP, ProMP
from ..policy import ProMPPolicy, make_controller

__all__ = ["EpisodicWeightSpace", "whitening_factor", "principal_factor", "require_weight_vector",
           "with_mean", "weight_distribution", "DEFAULT_UNSTABLE_RETURN"]

#: controllers whose primitive has one weight vector to search over
SEARCHABLE_CONTROLLERS = ("model_based", "model_free", "mixture")

#: return given to an episode whose simulation blew up or whose controller failed.
DEFAULT_UNSTABLE_RETURN = -1e7


def require_weight_vector(policy) -> None:
    """A ValueError unless the policy's controller is one of :data:`SEARCHABLE_CONTROLLERS` and a
    TypeError unless ``policy.promp`` has weights to search over (a ProMP, a ContextualProMP, a
    ModelFreeProMP, or for ``controller="mixture"`` a list of ModelFreeProMPs)."""
    name = getattr(policy, "controller_name", "model_based")
    if name not in SEARCHABLE_CONTROLLERS:
        raise ValueError(f"policy must use one of the controllers {SEARCHABLE_CONTROLLERS}, got controller={name!r}")
    promp = getattr(policy, "promp", None)
    if name == "mixture":
        if not (isinstance(promp, (list, tuple)) and promp and all(isinstance(p, ModelFreeProMP) for p in promp)):
            raise TypeError(f"policy.promp must be a non-empty list of ModelFreeProMP for controller='mixture', "
                            f"got {type(promp).__name__}")
        return
    if not isinstance(promp, (ProMP, ContextualProMP, ModelFreeProMP)):
        raise TypeError(f"policy.promp must be a ProMP, a ContextualProMP or a ModelFreeProMP (a weight vector to "
                        f"search over), got {type(promp).__name__}; a blend of primitives has no single weight vector")


def weight_distribution(promp) -> tuple[np.ndarray, np.ndarray]:
    """``(mu_w, Sigma_w)`` of the weight vector the RL layer searches.

    A ProMP's (or ContextualProMP's, ModelFreeProMP's) own; for a list of primitives (a mixture,
    Sec. 3.3.7) their means stacked in order and the block-diagonal covariance: the primitives are
    fitted independently, each to its own demonstration set, so nothing couples their weights.
    """
    if isinstance(promp, (list, tuple)):
        from scipy.linalg import block_diag

        return (np.concatenate([np.asarray(p.weight_mean, dtype=float) for p in promp]),
                block_diag(*[np.asarray(p.weight_cov, dtype=float) for p in promp]))
    return np.asarray(promp.weight_mean, dtype=float), np.asarray(promp.weight_cov, dtype=float)


def with_mean(promp, weight_mean):
    """``promp`` with its weight mean replaced by ``weight_mean`` (covariance, bases and settings kept).

    A :class:`~promp_gym.core.promp.ProMP`, a :class:`~promp_gym.core.promp.ContextualProMP` (whose
    result is the ProMP of one context: that mean with the conditioned covariance) or a
    :class:`~promp_gym.control.model_free.ModelFreeProMP`; the model-free one is a new learned
    distribution (its ``demonstrated`` is itself, module docstring).  A list of ModelFreeProMPs (a
    mixture) gets ``weight_mean`` split in the order of :func:`weight_distribution`.
    """
    if isinstance(promp, (list, tuple)):
        w = np.asarray(weight_mean, dtype=float)
        sizes = [p.weight_cov.shape[0] for p in promp]
        if w.shape != (sum(sizes),):
            raise ValueError(f"weight_mean must have shape ({sum(sizes)},) (the primitives' weights stacked), "
                             f"got {w.shape}")
        parts = np.split(w, np.cumsum(sizes)[:-1])
        return [with_mean(p, part) for p, part in zip(promp, parts)]
    if isinstance(promp, ModelFreeProMP):
        return promp._replace(weight_mean, promp.weight_cov)
    if isinstance(promp, (ProMP, ContextualProMP)):
        return ProMP(promp.basis, promp.n_dof, weight_mean, promp.weight_cov, promp.duration)
    raise TypeError(f"promp must be a ProMP, a ContextualProMP or a ModelFreeProMP, got {type(promp).__name__}")


def whitening_factor(cov: np.ndarray) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor ``L`` of ``cov`` and the jitter that was needed.

    A fitted weight covariance can be numerically semi-definite; ``jitter * I`` is added
    (starting at ``1e-12 * mean(diag)``, ten-fold until Cholesky succeeds) and returned
    so that callers can record it.
    """
    cov = np.asarray(cov, dtype=float)
    try:
        return np.linalg.cholesky(cov), 0.0
    except np.linalg.LinAlgError:
        pass
    cov = nearest_spd(cov)
    scale = max(float(np.mean(np.diag(cov))), 1e-300)
    jitter = 1e-12 * scale
    for _ in range(12):
        try:
            return np.linalg.cholesky(cov + jitter * np.eye(len(cov))), jitter
        except np.linalg.LinAlgError:
            jitter *= 10
    raise ValueError("the weight covariance is not positive definite even after regularisation")


#: eigenvalues at or below this fraction of the largest are not principal directions (:func:`principal_factor`)
_PRINCIPAL_TOLERANCE = 1e-10


def principal_factor(cov: np.ndarray, n_components: int) -> np.ndarray:
    """``B = U_r diag(sqrt(lambda_r))`` of the ``n_components`` largest eigenpairs of ``cov``
    (``(D, r)``; columns ordered by decreasing eigenvalue, each eigenvector's sign fixed so that
    its largest-magnitude entry is positive, for reproducible coordinates).  A ``ValueError`` unless
    ``n_components`` is an integer in ``[1, D]`` and ``cov`` has that many eigenvalues above 1e-10 of
    its largest (below that they are round-off or an SPD projection's floor, not a spread)."""
    cov = np.asarray(cov, dtype=float)
    dim = cov.shape[0]
    if (isinstance(n_components, bool) or not isinstance(n_components, (int, np.integer))
            or not 1 <= n_components <= dim):
        raise ValueError(f"n_components must be None or an integer in [1, {dim}], got {n_components!r}")
    all_vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    order = np.argsort(all_vals)[::-1][:n_components]
    vals, vecs = all_vals[order], vecs[:, order]
    # relative: round-off (1e-17) and nearest_spd's floor (1e-12 of the largest) are not directions of the
    # demonstrations; an exact-zero test let them in as searched components (the shipped refinements' last
    # components are 3e-4, 1e-4 and 3e-2 of their largest eigenvalue)
    floor = _PRINCIPAL_TOLERANCE * max(float(vals[0]), 0.0)
    if vals[-1] <= floor:
        raise ValueError(f"the weight covariance has only {int(np.sum(all_vals > floor))} eigenvalues above "
                         f"{_PRINCIPAL_TOLERANCE:g} of its largest, n_components={n_components} asks for more")
    sign = np.sign(vecs[np.argmax(np.abs(vecs), axis=0), np.arange(vecs.shape[1])])
    return vecs * sign * np.sqrt(vals)


class EpisodicWeightSpace(gym.Env):
    """
    ## Description

    One step of this environment runs one complete episode of the wrapped promp-gym
    task.  The action is the primitive's mean weight vector in whitened coordinates
    around the imitation policy's distribution ``N(mu_w, Sigma_w)`` (module docstring);
    the policy's controller executes ``N(mu_w + L action_scale a, Sigma_w)``.  Every
    episode of this env is one step long (``terminated=True``): an episodic, contextual
    bandit, as in episodic policy search (Deisenroth, Neumann & Peters 2013).

    ## Action Space

    ``Box(-1, 1, (d*K,), float32)``: whitened weight offsets divided by ``action_scale``
    (the box bounds, a symmetric normalised box, are what SB3 recommends; SB3 clips its
    actions to it, so ``action_scale`` sets how far PPO can move from the demonstrations,
    in standard deviations).  ``step`` accepts any finite vector of that shape: the
    episodic optimisers search the unbounded space.

    ## Observation Space

    The task's context at reset (``base.context()`` for tasks that have one, a Box of
    ``base.context_space``'s shape).  For tasks without a context the observation is the
    constant ``[1.0]`` (in ``Box(0, 1, (1,))``): stable-baselines3's ``MlpPolicy`` rejects a
    zero-dimensional observation, and a constant feature is the bias input of a
    context-free upper-level policy.

    ## Rewards

    The task episode's return.  An episode that blows up (``info["sim_unstable"]``), whose
    controller raises or whose action is not finite gets ``min(unstable_return, its return so
    far)`` (default ``DEFAULT_UNSTABLE_RETURN = -1e7``; the minimum, so that a blow-up never scores
    better than the task charged it: ViaPoint-v0 charges a non-finite state far more), one whose
    return is not finite gets ``unstable_return``; all get ``info["unstable"] = True``.
    ``unstable_return`` should lie below the task's worst finite return within the search's reach
    (on ViaPoint-v0 an action of 1e6 returns -2e11): a penalty above it ranks a blow-up better than
    a bad but finite rollout.

    ## Episode End

    After one step (``terminated=True``).

    ## Arguments

    :param env: the task environment or its ID (a promp-gym task: it provides
        ``state_from_observation``, and ``dynamics_model()`` for a model-based policy).
    :param policy: the imitation :class:`~promp_gym.policy.ProMPPolicy` with a model-based, a
        model-free or a mixture controller; its ProMP(s) and controller settings define the
        whitening and the controller.
    :param action_scale: whitened offset per unit of action (default 1).
    :param unstable_return: reward of a blown-up episode.
    :param deterministic: switch the controller's injected noise off.
    :param n_components: ``None`` (default): whiten with the Cholesky factor, the action has
        ``d*K`` entries.  An integer ``r``: search the ``r`` leading principal directions of
        ``Sigma_w`` (module docstring); the action has ``r`` entries.

    For a contextual policy (its primitive a ``ContextualProMP``, the task a goal-conditioned
    env) the observation is the context ``s = desired_goal[context_dims]`` of the episode
    (``Box(-inf, inf, (len(context_dims),), float32)``) and the whitening is around the
    conditioned mean for ``s``; :attr:`context` holds it between ``reset`` and ``step``.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": []}

    def __init__(self, env, policy, action_scale: float = 1.0, unstable_return: float = DEFAULT_UNSTABLE_RETURN,
                 deterministic: bool = False, n_components: int | None = None):
        if not isinstance(policy, ProMPPolicy):
            raise TypeError(f"policy must be a ProMPPolicy, got {type(policy).__name__}")
        require_weight_vector(policy)
        action_scale = positive("action_scale", action_scale)
        if not isinstance(deterministic, (bool, np.bool_)):
            raise TypeError(f"deterministic must be True or False, got {deterministic!r}")
        if not is_number(unstable_return):   # True was a return of 1.0
            raise ValueError(f"unstable_return must be a finite number, got {unstable_return!r}")
        if isinstance(env, str):
            env = gym.make(env, **policy.env_kwargs)
        base = env.unwrapped
        # the policy's controller was built for its own env; a task of another shape would score
        # every rollout as a blow-up instead of failing here
        n_dof = (policy.primitives or [policy.promp])[0].n_dof
        if getattr(base, "n_dof", n_dof) != n_dof:
            raise ValueError(f"env has {base.n_dof} DoFs but the policy's ProMP has {n_dof}")
        if base.action_space.shape != policy.action_space.shape:
            raise ValueError(f"env's action space {base.action_space.shape} differs from the policy's "
                             f"{policy.action_space.shape}")
        planned = getattr(policy.controller, "horizon", None)     # None: a contextual policy, per-episode controllers
        if planned is not None and base.horizon != planned:
            raise ValueError(f"env's horizon {base.horizon} differs from the policy controller's {planned} steps")
        self.task = env
        self.base = base
        self.policy = policy
        self.promp = policy.promp
        self.action_scale = float(action_scale)
        self.unstable_return = float(unstable_return)
        self.deterministic = bool(deterministic)
        self.contextual = bool(getattr(policy, "contextual", False))
        if self.contextual:   # the mean is the conditioned mean of each episode's context (mean_weights)
            self._weight_mean, weight_cov = None, self.promp.weight_cov
        else:
            self._weight_mean, weight_cov = weight_distribution(self.promp)
        if n_components is None:
            self.chol, self.whitening_jitter = whitening_factor(weight_cov)
            dim = weight_cov.shape[0]
        else:
            self.chol, self.whitening_jitter = principal_factor(weight_cov, n_components), 0.0
            dim = int(n_components)
        self.n_components = None if n_components is None else int(n_components)
        self.action_space = spaces.Box(-1.0, 1.0, (dim,), np.float32)
        ctx_space = getattr(self.base, "context_space", None)
        self.has_context = ctx_space is not None or self.contextual
        self.context = None
        if self.contextual:
            self.observation_space = spaces.Box(-np.inf, np.inf, (len(policy.context_dims),), np.float32)
        elif self.has_context:
            self.observation_space = spaces.Box(ctx_space.low.astype(np.float32), ctx_space.high.astype(np.float32),
                                                ctx_space.shape, np.float32)
        else:
            self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        model_free = policy.controller_name in ("model_free", "mixture")
        self._dynamics = None if model_free else self.base.dynamics_model()
        self._obs = None
        self._task_seed = None
        self._ctrl_rng = None

    # ------------------------------------------------------------------ helpers
    def mean_weights(self, context=None) -> np.ndarray:
        """The weights that ``a = 0`` executes: ``mu_w``, or for a contextual policy the conditioned
        mean ``O phi(s) + o`` of ``context`` (default: the context of the current episode).  A copy:
        changing it changes neither the policy nor the whitening."""
        if not self.contextual:
            return self._weight_mean.copy()
        if context is None:
            if self.context is None:
                raise RuntimeError("call reset() first (or pass the context): the whitening of a contextual "
                                   "policy is around the mean of the episode's context")
            context = self.context
        return self.policy.promp_for_context(context).weight_mean

    def weights(self, action, context=None) -> np.ndarray:
        """Weight vector ``mu_w + L (action_scale * a)`` of an action (or batch of actions);
        contextual policies: around the conditioned mean of ``context`` (see :meth:`mean_weights`)."""
        a = np.asarray(action, dtype=float)
        return self.mean_weights(context) + (self.action_scale * a) @ self.chol.T

    def action_of(self, weights, context=None) -> np.ndarray:
        """Inverse of :meth:`weights`: the action whose weight vector is ``weights`` (with
        ``n_components``: of its projection onto the searched subspace)."""
        from scipy.linalg import solve_triangular

        w = np.asarray(weights, dtype=float) - self.mean_weights(context)
        if self.n_components is not None:
            return np.linalg.lstsq(self.chol, w.T, rcond=None)[0].T / self.action_scale
        return solve_triangular(self.chol, w.T, lower=True).T / self.action_scale

    def promp_for(self, action, context=None):
        """The distribution executed for ``action``: ``N(weights(action), Sigma_w)`` (a ProMP, a
        ModelFreeProMP for a model-free policy, a list of them for a mixture)."""
        return with_mean(self.promp, self.weights(action, context))

    def controller_for(self, action, context=None):
        """The controller that runs the task episode of ``action`` (the policy's kind and settings)."""
        return make_controller(self.policy.controller_name, self.promp_for(action, context),
                               self.policy.controller_kwargs, horizon=self.base.horizon, dt=self.base.dt,
                               dynamics=self._dynamics)

    def _context_obs(self):
        if self.contextual:
            return np.asarray(self.context, dtype=np.float32).reshape(self.observation_space.shape)
        if self.has_context:
            return np.asarray(self.base.context(), dtype=np.float32).reshape(self.observation_space.shape)
        return np.ones(1, dtype=np.float32)

    # ---------------------------------------------------------------- gym API
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._task_seed = int(self.np_random.integers(2 ** 31 - 1))
        self._ctrl_rng = np.random.default_rng(int(self.np_random.integers(2 ** 63 - 1)))
        self._task_obs, _ = self.task.reset(seed=self._task_seed, options=options)
        if self.contextual:
            self.context = self.policy.context_from_observation(self._task_obs).astype(float)
        self._obs = self._context_obs()
        return self._obs.copy(), {"task_seed": self._task_seed}

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        # one whitened weight vector; a (4, 10) array for Box(40,) is refused, not flattened
        a = action_vector(action, self.action_space.shape[0], "whitened weights")
        info = {"task_seed": self._task_seed}
        ret, unstable, final = 0.0, False, {}
        if not np.all(np.isfinite(a)):
            unstable, info["error"] = True, "non-finite action"
        else:
            try:
                ctrl = self.controller_for(a)
                obs, t, done = self._task_obs, 0, False
                while not done:
                    if isinstance(obs, dict):   # GoalEnv observation
                        y = self.policy.observable_state({k: np.asarray(v, dtype=float)[None]
                                                          for k, v in obs.items()})[0]
                    else:   # [q, qdot], and the sensor readings a model-free ProMP models
                        y = self.policy.observable_state(np.asarray(obs, dtype=float)[None])[0]
                    u = ctrl.act(y, t, rng=self._ctrl_rng, deterministic=self.deterministic)
                    obs, r, term, trunc, final = self.task.step(np.asarray(u, dtype=self.base.action_space.dtype))
                    ret += float(r)
                    t += 1
                    done = term or trunc
                unstable = bool(final.get("sim_unstable", False)) or not math.isfinite(ret)
            except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
                unstable, info["error"] = True, f"{type(exc).__name__}: {exc}"
        for key, value in final.items():
            if isinstance(value, (bool, int, float, np.floating, np.integer)):
                info[key] = value
        info["episode_return"] = ret
        info["unstable"] = unstable
        info["is_success"] = bool(final.get("is_success", False)) and not unstable
        if not unstable:
            reward = ret
        else:   # never better than the task's own (finite) charge
            reward = min(self.unstable_return, ret) if math.isfinite(ret) else self.unstable_return
        self._obs = None  # one task episode per reset
        return self._context_obs(), float(reward), True, False, info
