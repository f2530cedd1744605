"""Tests of promp_gym.rl.optimizers: PoWER, episodic REPS, contextual REPS, CMA-ES.

Tolerances.  Convergence tests run one fixed seed on a quadratic ``R = -||theta - theta*||^2``
in 10 dimensions from mean 0 (``||theta*|| = 2.7``, i.e. several demonstration standard deviations
away) with the stated budget; each bound is at least 1.6x the worst final distance observed over
20 seeds of the same configuration (so the test is not tuned to its seed).  Dual/KL identities
are checked to the optimiser's tolerance (1e-6); checkpoint round trips must be bit-identical.
"""
import json
import math
import warnings

import numpy as np
import pytest
from scipy import optimize

from promp_gym.rl.optimizers import (CMAES, OPTIMIZERS, ContextualREPS, EpisodicREPS, Optimizer,
                                     PoWER, kl_to_uniform, make_optimizer, optimizer_from_state,
                                     reps_dual_weights)

DIM = 10


def sphere_target(seed=1000):
    return np.random.default_rng(seed).uniform(-2.0, 2.0, DIM)


def sphere_returns(x, target):
    return -np.sum((x - target) ** 2, axis=1)


def run_sphere(opt, n, iterations, target):
    for _ in range(iterations):
        x = opt.ask(n)
        opt.tell(x, sphere_returns(x, target))
    return float(np.linalg.norm(opt.mean - target))


def roundtrip(state, tmp_path):
    """state -> npz (arrays, allow_pickle=False) + one JSON string for everything else -> state."""
    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    rest = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    path = tmp_path / "opt.npz"
    np.savez(path, __json__=np.array(json.dumps(rest, allow_nan=False)), **arrays)
    with np.load(path, allow_pickle=False) as data:
        out = json.loads(str(data["__json__"]))
        out.update({k: data[k] for k in data.files if k != "__json__"})
    return out


# ----------------------------------------------------------------------------- convergence
@pytest.mark.parametrize("name, kwargs, n, iterations, bound", [
    # 1000 episodes; worst over 20 seeds 0.046
    ("power", {}, 20, 50, 0.1),
    # 2000 episodes, default epsilon 0.5; worst over 20 seeds 0.19 (REPS shrinks its variance at
    # every update and is the slowest of the three)
    ("reps", {}, 40, 50, 0.3),
    # 1000 episodes; worst over 20 seeds 0.037
    ("cmaes", {"popsize": 20}, 20, 50, 0.1),
])
def test_optimizer_maximises_a_concave_quadratic(name, kwargs, n, iterations, bound):
    target = sphere_target()
    opt = make_optimizer(name, DIM, seed=0, **kwargs)
    start = np.linalg.norm(opt.mean - target)
    dist = run_sphere(opt, n, iterations, target)
    assert start > 2.5
    assert dist < bound, f"{name}: ||mean - theta*|| = {dist:.4f} after {n * iterations} episodes"
    assert opt.n_iterations == iterations and opt.n_evaluations == n * iterations


def test_contextual_reps_learns_a_linear_context_dependent_optimum():
    """theta*(s) = M s + b, s ~ U[-1, 1]^2, dim 4; 60 x 40 episodes; worst over 5 seeds 0.05."""
    rng = np.random.default_rng(2)
    m, b = rng.uniform(-1, 1, (4, 2)), rng.uniform(-1, 1, 4)
    opt = ContextualREPS(4, n_context=2, seed=0)
    ctx_rng = np.random.default_rng(10)
    for _ in range(60):
        s = ctx_rng.uniform(-1, 1, (40, 2))
        x = opt.ask(40, contexts=s)
        opt.tell(x, -np.sum((x - s @ m.T - b) ** 2, axis=1), s)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 5), np.linspace(-1, 1, 5)), -1).reshape(-1, 2)
    err = np.linalg.norm(opt.mean_for(grid) - (grid @ m.T + b), axis=1).max()
    assert err < 0.15
    np.testing.assert_allclose(opt.gain, m, atol=0.1)
    np.testing.assert_allclose(opt.mean, b, atol=0.1)
    np.testing.assert_allclose(opt.mean_for(grid[3]), opt.mean_for(grid)[3], rtol=0, atol=1e-12)


def test_contextual_reps_quadratic_features_run_and_improve():
    rng = np.random.default_rng(3)
    m, b = rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, 3)
    opt = ContextualREPS(3, n_context=2, seed=1, features="quadratic", n_reuse=2)
    ctx_rng = np.random.default_rng(11)
    for _ in range(30):
        s = ctx_rng.uniform(-1, 1, (30, 2))
        x = opt.ask(30, s)
        opt.tell(x, -np.sum((x - s @ m.T - b) ** 2, axis=1), s)
    grid = ctx_rng.uniform(-1, 1, (20, 2))
    assert np.linalg.norm(opt.mean_for(grid) - (grid @ m.T + b), axis=1).max() < 0.3


# ----------------------------------------------------------------------------- REPS dual and KL
@pytest.mark.parametrize("epsilon", [0.1, 0.5, 1.0, 2.0])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_reps_weights_meet_the_kl_bound(epsilon, scale):
    """At the dual optimum KL(p || uniform) = epsilon (bound active) for any return scale."""
    rng = np.random.default_rng(4)
    r = scale * rng.standard_normal(50) - 7.0 * scale
    p, info = reps_dual_weights(r, epsilon)
    assert p.shape == (50,) and abs(p.sum() - 1.0) < 1e-12 and np.all(p >= 0)
    assert kl_to_uniform(p) <= epsilon + 1e-6
    assert kl_to_uniform(p) == pytest.approx(epsilon, abs=1e-6)
    assert info["kl"] == pytest.approx(kl_to_uniform(p), abs=1e-12)
    # eta is the minimiser of g(eta) = eta eps + eta log mean exp(R / eta): compare with a
    # bounded scalar search on the same (max-shifted) dual
    rmax = r.max()

    def g(log_eta):
        eta = math.exp(log_eta)
        return eta * epsilon + rmax + eta * math.log(np.mean(np.exp((r - rmax) / eta)))

    lo, hi = math.log(scale * 1e-4), math.log(scale * 1e4)
    ref = optimize.minimize_scalar(g, bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-10})
    assert info["eta"] == pytest.approx(math.exp(ref.x), rel=1e-4)


def test_reps_dual_reports_convergence_where_its_optimality_conditions_hold():
    """On 500 random return vectors (seed 0) every solve meets the bound to 1e-6 and says it converged;
    L-BFGS-B's own flag had said False on about 1.6 % of such solves (line-search ends at ftol 1e-15)."""
    rng = np.random.default_rng(0)
    for _ in range(500):
        n = int(rng.integers(5, 200))
        epsilon = float(rng.uniform(0.1, 1.0))
        _, info = reps_dual_weights(rng.standard_normal(n) * rng.uniform(0.1, 100), epsilon)
        assert info["kl"] == pytest.approx(epsilon, abs=1e-6)   # (epsilon <= 1 < log 5: the bound binds)
        assert info["dual_converged"]


def test_reps_dual_edge_cases():
    # equal returns: uniform weights, KL 0
    p, info = reps_dual_weights(np.full(8, 3.0), 0.5)
    np.testing.assert_allclose(p, 1 / 8)
    assert info["kl"] == 0.0
    # epsilon >= log N cannot bind: greedy weights, KL <= log N
    r = np.arange(5.0)
    p, info = reps_dual_weights(r, 10.0)
    assert kl_to_uniform(p) <= math.log(5) + 1e-9
    assert p.argmax() == 4 and p[4] > 0.999


def test_a_failed_dual_solve_is_reported_not_hidden(monkeypatch):
    """When scipy's minimiser fails (here: it returns its start point with success=False) and the
    weights it leaves miss the KL bound, ``dual_converged`` says False, in reps_dual_weights and in
    the REPS update's ``info`` (the flag is how the training loop would notice a bad update)."""
    from promp_gym.rl import optimizers as optimizers_module

    def failed(fun, x0, **kwargs):
        return optimize.OptimizeResult(x=np.asarray(x0, dtype=float), success=False, status=2,
                                       message="ABNORMAL_TERMINATION_IN_LNSRCH")

    monkeypatch.setattr(optimizers_module.optimize, "minimize", failed)
    r = np.random.default_rng(6).standard_normal(50)
    with pytest.warns(RuntimeWarning, match="REPS dual not solved"):
        p, info = reps_dual_weights(r, 0.1)
    # eta = 1 return std is not the optimum: its weights broke the bound (KL > 0.1), so the update
    # went only part of the way from uniform weights towards them, to the bound
    assert info["dual_converged"] is False and 0 < info["repaired_fraction"] < 1
    assert kl_to_uniform(p) == pytest.approx(0.1, rel=1e-6)
    opt = EpisodicREPS(3, seed=0, epsilon=0.1)
    with pytest.warns(RuntimeWarning, match="REPS dual not solved"):
        opt.tell(np.random.default_rng(7).standard_normal((50, 3)), r)
    assert opt.info["dual_converged"] is False


def test_contextual_dual_matches_features_and_kl():
    rng = np.random.default_rng(5)
    s = rng.uniform(-1, 1, (60, 2))
    r = 3.0 * s[:, 0] - s[:, 1] + rng.standard_normal(60)
    p, info = reps_dual_weights(r, 0.5, features=s)
    assert kl_to_uniform(p) == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(p @ s, s.mean(axis=0), atol=1e-6)
    # the baseline absorbs the context-explained part of the return: v ~ (3, -1)
    np.testing.assert_allclose(info["v"], [3.0, -1.0], atol=0.6)


def test_reps_update_respects_the_bound_and_fits_the_weighted_gaussian():
    target = sphere_target()
    opt = EpisodicREPS(DIM, seed=3, epsilon=0.7, cov_prior_count=0, unbiased_cov=False)
    x = opt.ask(200)
    r = sphere_returns(x, target)
    opt.tell(x, r)
    p = opt.last_weights
    assert kl_to_uniform(p) <= 0.7 + 1e-6
    assert opt.info["kl"] == pytest.approx(0.7, abs=1e-6)
    np.testing.assert_allclose(opt.mean, p @ x, rtol=0, atol=1e-12)
    d = x - p @ x
    np.testing.assert_allclose(opt.cov, (d * p[:, None]).T @ d, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("target", ["scaled_previous", "previous"])
def test_reps_covariance_is_the_documented_map_blend_with_its_target(target):
    """Second update of a 4-d REPS (seed 2, 30 samples, default prior): the new covariance is
    ``(nu T + N_eff Sigma_w) / (nu + N_eff)`` recomputed from ``last_weights``, with the documented
    default ``nu`` (4 dim for "scaled_previous", dim for "previous"), ``T`` the previous covariance
    rescaled to ``tr(Sigma_w)`` ("scaled_previous") or as it is ("previous"), and ``Sigma_w`` the
    weighted second moment divided by ``1 - sum p^2``; rtol 1e-9.  (The floor min_std = 1e-3 is far
    below the eigenvalues.)"""
    dim = 4
    target_point = np.arange(dim) / 2.0
    opt = EpisodicREPS(dim, seed=2, cov_shrink_target=target)
    x = opt.ask(30)
    opt.tell(x, -np.sum((x - target_point) ** 2, axis=1))
    old = opt.cov
    assert np.ptp(np.linalg.eigvalsh(old)) > 0.05     # an anisotropic previous covariance
    x = opt.ask(30)
    opt.tell(x, -np.sum((x - target_point) ** 2, axis=1))
    p = opt.last_weights
    d = x - p @ x
    sw = (d * p[:, None]).T @ d / (1.0 - np.sum(p ** 2))
    n_eff = 1.0 / np.sum(p ** 2)
    assert opt.info["n_eff"] == pytest.approx(n_eff, rel=1e-12)
    nu = 4.0 * dim if target == "scaled_previous" else float(dim)
    t = old * np.trace(sw) / np.trace(old) if target == "scaled_previous" else old
    lam = n_eff / (n_eff + nu)
    np.testing.assert_allclose(opt.cov, (1.0 - lam) * t + lam * sw, rtol=1e-9, atol=1e-14)
    if target == "scaled_previous":   # the update sets the total variance fully
        assert np.trace(opt.cov) == pytest.approx(np.trace(sw), rel=1e-9)


# ----------------------------------------------------------------------------- PoWER specifics
def test_power_update_is_the_reward_weighted_average_of_the_best_rollouts():
    opt = PoWER(3, seed=0, n_best=4, transform="raw", adapt_cov=False, reuse=False)
    x = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 1.0, 1.0], [5.0, 5.0, 5.0]])
    r = np.array([1.0, 2.0, 3.0, 4.0, 0.5])  # the last one is not among the 4 best
    opt.tell(x, r)
    w = r[:4] / r[:4].sum()
    np.testing.assert_allclose(opt.mean, w @ x[:4], atol=1e-12)
    np.testing.assert_allclose(opt.cov, np.eye(3))  # adapt_cov=False keeps sigma^2 I
    with pytest.raises(ValueError, match="returns must be > 0"):
        opt.tell(x, -r)


@pytest.mark.parametrize("beta", [5.0, 2.0])
def test_power_exp_transform_is_the_documented_one(beta):
    """``transform="exp"``: ``w_i = exp(beta (R_i - max R) / (max R - min R))``; with one update from
    mean 0 the new mean is that weighted average of the samples (to 1e-12)."""
    opt = PoWER(1, seed=0, beta=beta, reuse=False, adapt_cov=False)
    x = np.array([[0.0], [1.0], [2.0]])
    r = np.array([0.0, 1.0, 2.0])
    opt.tell(x, r)
    w = np.exp(beta * (r - 2.0) / 2.0)
    np.testing.assert_allclose(opt.mean, w @ x / w.sum(), rtol=0, atol=1e-12)
    assert opt.info["n_eff"] == pytest.approx(w.sum() ** 2 / np.sum(w ** 2), rel=1e-12)


def test_power_memory_keeps_the_best_rollouts_so_far():
    opt = PoWER(2, seed=0, n_best=3)
    opt.tell(np.array([[1.0, 0], [2, 0], [3, 0]]), [10.0, 20.0, 30.0])
    opt.tell(np.array([[0, 1.0], [0, 2], [0, 3]]), [1.0, 25.0, 2.0])
    state = opt.state_dict()
    np.testing.assert_array_equal(state["memory_returns"], [30.0, 25.0, 20.0])
    assert opt.info["n_from_memory"] == 2
    # rank transform: weights log(n+1) - log(rank), invariant to monotone changes of the returns
    a, b = PoWER(2, seed=0, transform="rank"), PoWER(2, seed=0, transform="rank")
    xs = a.ask(8)
    a.tell(xs, np.arange(8.0))
    b.tell(xs, np.exp(np.arange(8.0)))
    np.testing.assert_allclose(a.mean, b.mean, atol=1e-12)


def test_power_covariance_has_the_floor():
    opt = PoWER(3, seed=0, n_best=2, min_std=0.05, cov_learning_rate=1.0)
    x = np.zeros((4, 3))  # all offsets zero: the weighted second moment is 0
    opt.tell(x, [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(np.linalg.eigvalsh(opt.cov), 0.05 ** 2, rtol=1e-9)


# ----------------------------------------------------------------------------- CMA-ES specifics
def test_cmaes_batch_size_and_call_order():
    opt = CMAES(DIM, seed=0, popsize=6)
    assert opt.required_batch_size == 6 and opt.popsize == 6
    with pytest.raises(ValueError, match="population size 6"):
        opt.ask(5)
    with pytest.raises(RuntimeError, match="preceding ask"):
        opt.tell(np.zeros((6, DIM)), np.zeros(6))
    x = opt.ask(6)
    assert x.shape == (6, DIM) and x.dtype == np.float64
    with pytest.raises(ValueError, match=r"samples must have shape \(6, 10\)"):
        opt.tell(x[:5], np.zeros(5))
    opt.tell(x, -np.sum(x ** 2, axis=1))
    default = CMAES(DIM, seed=0)
    assert default.popsize == 4 + int(3 * math.log(DIM))  # cma's default


def test_cmaes_is_started_at_the_mean_with_sigma_and_leaves_global_random_state_alone():
    mean = np.linspace(-1, 1, DIM)
    opt = CMAES(DIM, mean=mean, sigma=1.0, seed=0)  # seed 0 is an ordinary seed here
    np.testing.assert_array_equal(opt.mean, mean)
    # cma perturbs the initial C by 1e-5 * i on the diagonal (to break ties); sigma0^2 I otherwise
    np.testing.assert_allclose(opt.cov, np.eye(DIM), atol=1e-3)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    x1 = opt.ask()
    assert np.array_equal(np.random.get_state()[1], before)
    # interleaved use of numpy's global generator does not change the samples
    other = CMAES(DIM, mean=mean, seed=0)
    np.random.standard_normal(1000)
    np.testing.assert_array_equal(other.ask(), x1)
    third = CMAES(DIM, mean=mean, seed=1)
    assert not np.array_equal(third.ask(), x1)


def test_cmaes_uses_the_given_initial_step_size():
    """``CMAES(sigma=0.3)``: cma's step size is 0.3, ``cov`` 0.09 I, and the std of 4000 asked samples
    (seed 0, no tell) is 0.3 in every coordinate within 5 % (SE of a std 1.1 %)."""
    opt = CMAES(DIM, sigma=0.3, seed=0)
    assert opt.step_size == pytest.approx(0.3, rel=1e-12) and opt.sigma0 == 0.3
    np.testing.assert_allclose(opt.cov, 0.09 * np.eye(DIM), atol=1e-5)
    samples = np.concatenate([opt.ask() for _ in range(4000 // opt.popsize)])
    assert samples.shape[0] >= 3990
    np.testing.assert_allclose(samples.std(axis=0), 0.3, rtol=0.05)
    np.testing.assert_allclose(samples.mean(axis=0), 0.0, atol=4 * 0.3 / np.sqrt(samples.shape[0]))


def test_contextual_reps_without_ridge_survives_a_context_constant_within_the_batch():
    """ridge=0 with residual_dof: the leverage of a singular design falls back to least squares, as
    the regression does (it raised LinAlgError)."""
    rng = np.random.default_rng(0)
    opt = ContextualREPS(3, seed=0, n_context=2, ridge=0.0, residual_dof=True)
    contexts = np.c_[rng.uniform(-1, 1, 20), np.full(20, 0.7)]
    x = opt.ask(20, contexts)
    opt.tell(x, -np.sum(x ** 2, axis=1), contexts)
    assert np.all(np.isfinite(opt.cov)) and np.linalg.eigvalsh(opt.cov).min() > 0


def test_contextual_reps_ridge_pulls_the_gain_towards_its_previous_value():
    """Gain [[1], [2]], a huge ridge (1e12) and returns that do not depend on the context (seed 0): the
    regression has no evidence about the gain, and the ridge keeps it at its previous value (the
    docstring's ``ridge ||(A - A_old) D||^2``), not at 0."""
    rng = np.random.default_rng(0)
    opt = ContextualREPS(2, seed=0, n_context=1, gain=[[1.0], [2.0]], ridge=1e12)
    for _ in range(2):
        s = rng.uniform(-1, 1, (30, 1))
        x = opt.ask(30, s)
        opt.tell(x, rng.standard_normal(30), s)
    np.testing.assert_allclose(opt.gain, [[1.0], [2.0]], atol=1e-3)


def test_contextual_reps_quadratic_baseline_matches_every_feature_moment():
    """``features="quadratic"``, 2 contexts: the REPS weights match the sample mean of every feature
    ``s_1, s_2, s_1^2, s_1 s_2, s_2^2`` (the dual's optimality condition) to 1e-6 -- the cross term
    too, although the return depends on the contexts through ``s_1 s_2`` only (seed 0, 40 samples)."""
    rng = np.random.default_rng(0)
    opt = ContextualREPS(2, seed=0, n_context=2, features="quadratic")
    s = rng.uniform(-1, 1, (40, 2))
    x = opt.ask(40, s)
    opt.tell(x, 5.0 * s[:, 0] * s[:, 1] - np.sum(x ** 2, axis=1), s)
    p = opt.last_weights
    cz = (s - s.mean(axis=0)) / s.std(axis=0)   # the features are built from standardised contexts
    feats = np.c_[cz, cz[:, 0] ** 2, cz[:, 0] * cz[:, 1], cz[:, 1] ** 2]
    np.testing.assert_allclose(p @ feats, feats.mean(axis=0), rtol=0, atol=1e-6)
    assert opt.info["kl"] == pytest.approx(0.5, abs=1e-6) and opt.info["dual_converged"]


def test_contextual_reps_residual_dof_gives_the_textbook_residual_variance():
    """``residual_dof=True``, ridge 0, no covariance prior, equal returns (uniform weights), N = 20,
    two contexts: the covariance is ``RSS / (N - 3)`` of the least-squares fit of the samples on
    ``[1, s]`` (the docstring's ``(N - k) / N`` correction, ``k = 3``), rtol 1e-9."""
    rng = np.random.default_rng(1)
    opt = ContextualREPS(3, seed=1, n_context=2, ridge=0.0, residual_dof=True, cov_prior_count=0)
    s = rng.uniform(-1, 1, (20, 2))
    x = opt.ask(20, s)
    opt.tell(x, np.full(20, 3.0), s)
    np.testing.assert_allclose(opt.last_weights, 1 / 20, rtol=1e-12)
    design = np.c_[np.ones(20), s]
    resid = x - design @ np.linalg.lstsq(design, x, rcond=None)[0]
    np.testing.assert_allclose(opt.cov, resid.T @ resid / (20 - 3), rtol=1e-9)


@pytest.mark.parametrize("options", [{}, {"CMA_diagonal": True}])
def test_cmaes_cov_is_the_covariance_of_its_samples(options):
    """``cov`` (sigma^2 D C D) against 16,000 asked samples after 30 updates on an ill-conditioned
    quadratic, seed 0: every variance within 5 % (SE of a variance 1.1 %).  With ``CMA_diagonal``
    (the docstring's example option) ``cma`` keeps no covariance matrix; ``cov`` was all NaN."""
    opt = CMAES(4, seed=0, popsize=8, cma_options=options)
    for _ in range(30):
        x = opt.ask()
        opt.tell(x, -np.sum((x - np.arange(4)) ** 2 * np.array([1.0, 1e2, 1e4, 1e6]), axis=1))
    cov = opt.cov
    assert np.all(np.isfinite(cov)) and np.all(np.linalg.eigvalsh(cov) > 0)
    samples = np.concatenate([opt._ask_raw() for _ in range(2000)])
    np.testing.assert_allclose(np.var(samples, axis=0), np.diag(cov), rtol=0.05)


def test_cmaes_maximises():
    """tell passes -returns to cma (a minimiser): the best sample of a batch must gain weight."""
    opt = CMAES(2, seed=0, popsize=8)
    for _ in range(30):
        x = opt.ask()
        opt.tell(x, x[:, 0])  # maximise the first coordinate: mean must move right
    assert opt.mean[0] > 3.0


# ----------------------------------------------------------------------------- checkpoints
def _make(name, seed=7):
    if name == "contextual_reps":
        return make_optimizer(name, 5, seed=seed, n_context=2, n_reuse=2)
    if name == "cmaes":
        return make_optimizer(name, 5, seed=seed, popsize=6, mean=np.full(5, 0.3))
    if name == "reps":
        return make_optimizer(name, 5, seed=seed, n_reuse=3)
    return make_optimizer(name, 5, seed=seed)


def _step(opt, rng, n=6):
    target = np.arange(5.0) / 4
    if opt.contextual:
        s = rng.uniform(-1, 1, (n, opt.n_context))
        x = opt.ask(n, s)
        opt.tell(x, -np.sum((x - target - s.sum(1, keepdims=True)) ** 2, axis=1), s)
    else:
        x = opt.ask(n)
        opt.tell(x, -np.sum((x - target) ** 2, axis=1))
    return x


def _stepped(name, n_steps):
    """Optimiser ``name`` after ``n_steps`` ask/tell steps on the test objective (rng seed 0)."""
    opt = _make(name)
    rng = np.random.default_rng(0)
    for _ in range(n_steps):
        _step(opt, rng)
    return opt


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_state_dict_round_trip_resumes_identically(name, tmp_path):
    opt = _stepped(name, 5)
    state = opt.state_dict()
    # only arrays and JSON values; survives np.savez(allow_pickle=False) + json
    loaded = roundtrip(state, tmp_path)
    resumed = optimizer_from_state(loaded)
    assert type(resumed) is type(opt) and resumed.settings == opt.settings
    np.testing.assert_array_equal(resumed.mean, opt.mean)
    np.testing.assert_array_equal(resumed.cov, opt.cov)
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(4):
        xa, xb = _step(opt, rng_a), _step(resumed, rng_b)
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(resumed.mean, opt.mean)
        np.testing.assert_array_equal(resumed.cov, opt.cov)
    # the subclass entry point and load_state_dict work as well
    again = type(opt).from_state_dict(roundtrip(opt.state_dict(), tmp_path))
    fresh = _make(name, seed=99)
    fresh.load_state_dict(roundtrip(opt.state_dict(), tmp_path))
    for o in (again, fresh):
        np.testing.assert_array_equal(_step(o, np.random.default_rng(2)),
                                      _step(type(opt).from_state_dict(opt.state_dict()),
                                            np.random.default_rng(2)))


def test_cmaes_round_trip_with_a_pending_ask_and_seed_none(tmp_path):
    opt = CMAES(4, seed=None, popsize=5)
    for _ in range(3):
        x = opt.ask()
        opt.ask()  # an extra ask: draws another population, as cma does
        opt.tell(x, -np.sum(x ** 2, axis=1))
    pending = opt.ask()
    resumed = optimizer_from_state(roundtrip(opt.state_dict(), tmp_path))
    r = -np.sum(pending ** 2, axis=1)
    opt.tell(pending, r)
    resumed.tell(pending, r)  # the restored strategy has the same pending population
    np.testing.assert_array_equal(resumed.mean, opt.mean)
    np.testing.assert_array_equal(resumed.ask(), opt.ask())


def test_cmaes_replay_detects_a_tampered_history():
    opt = CMAES(4, seed=3, popsize=5)
    for _ in range(2):
        x = opt.ask()
        opt.tell(x, -np.sum(x ** 2, axis=1))
    state = opt.state_dict()
    state["history_returns"] = state["history_returns"][::-1].copy()
    with pytest.raises(ValueError, match="did not reproduce"):
        Optimizer.from_state_dict(state)


def test_load_state_dict_rejects_foreign_states():
    state = PoWER(3, seed=0).state_dict()
    with pytest.raises(ValueError, match="belongs to optimiser 'power'"):
        EpisodicREPS.from_state_dict(state)
    with pytest.raises(ValueError, match="dim=3"):
        PoWER(4, seed=0).load_state_dict(state)
    broken = dict(state)
    del broken["cov"]
    with pytest.raises(ValueError, match="missing the key 'cov'"):
        Optimizer.from_state_dict(broken)
    with pytest.raises(ValueError, match="must be one of"):
        Optimizer.from_state_dict({**state, "name": "sgd"})


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_a_state_with_nan_numbers_is_refused_not_resumed(name, tmp_path):
    """An edited checkpoint with a NaN in any array (or the step size) is refused by name."""
    opt = _stepped(name, 3)
    state = roundtrip(opt.state_dict(), tmp_path)
    keys = [k for k, v in state.items() if isinstance(v, (float, np.ndarray)) and np.asarray(v).dtype.kind == "f"
            and np.asarray(v).size]
    assert "mean" in keys or "initial_mean" in keys
    for key in keys:
        bad = dict(state)
        bad[key] = np.full_like(np.asarray(state[key], dtype=float), np.nan)
        with pytest.raises(ValueError, match=rf"state\['{key}'\] has NaN or inf"):
            optimizer_from_state(bad)
        with pytest.raises(ValueError, match=rf"state\['{key}'\] has NaN or inf"):
            _make(name).load_state_dict(bad)
    optimizer_from_state(state)   # the untouched state still loads


# ----------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_same_seed_same_numbers(name):
    a, b = _make(name, seed=5), _make(name, seed=5)
    for _ in range(3):
        np.testing.assert_array_equal(_step(a, np.random.default_rng(0)),
                                      _step(b, np.random.default_rng(0)))
    np.testing.assert_array_equal(a.mean, b.mean)


# ----------------------------------------------------------------------------- input validation
@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_bad_inputs_raise_value_errors_naming_the_argument(name):
    extra = {"n_context": 1} if name == "contextual_reps" else {}
    with pytest.raises((ValueError, TypeError), match="dim"):
        make_optimizer(name, 0, **extra)
    with pytest.raises(ValueError, match=r"mean must have shape \(3,\)"):
        make_optimizer(name, 3, mean=np.zeros(4), **extra)
    with pytest.raises(ValueError, match="sigma"):
        make_optimizer(name, 3, sigma=0.0, **extra)
    with pytest.raises(ValueError, match="seed"):
        make_optimizer(name, 3, seed=-1, **extra)
    opt = make_optimizer(name, 3, seed=0, popsize=4, **extra) if name == "cmaes" else \
        make_optimizer(name, 3, seed=0, **extra)
    n = opt.required_batch_size or 4
    ctx = np.zeros((n, 1)) if opt.contextual else None
    x = opt.ask(n, ctx) if opt.contextual else opt.ask(n)
    tell = (lambda s, r: opt.tell(s, r, ctx)) if opt.contextual else opt.tell
    with pytest.raises(ValueError, match="returns must be finite"):
        tell(x, np.array([1.0, np.nan] + [0.0] * (n - 2)))
    with pytest.raises(ValueError, match="returns must be finite"):
        tell(x, np.array([np.inf] + [0.0] * (n - 1)))
    with pytest.raises(ValueError, match=r"returns must have shape"):
        tell(x, np.zeros(n + 1))
    with pytest.raises(ValueError, match="samples must"):
        tell(x[:, :2], np.zeros(n))
    with pytest.raises(ValueError, match="samples must be finite"):
        bad = x.copy()
        bad[0, 0] = np.nan
        tell(bad, np.zeros(n))
    with pytest.raises((ValueError, TypeError), match="n must"):
        opt.ask(0, ctx) if opt.contextual else opt.ask(0)
    tell(x, np.zeros(n))  # a valid tell still works after the rejected ones


def test_contextual_inputs():
    opt = ContextualREPS(3, n_context=2, seed=0)
    with pytest.raises(ValueError, match=r"contexts must be given, shape \(4, 2\)"):
        opt.ask(4)
    with pytest.raises(ValueError, match=r"contexts must have shape \(4, 2\)"):
        opt.ask(4, np.zeros((4, 3)))
    x = opt.ask(4, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="contexts"):
        opt.tell(x, np.zeros(4))
    with pytest.raises(ValueError, match="context must have shape"):
        opt.mean_for(np.zeros(3))
    with pytest.raises(ValueError, match="gain must have shape"):
        ContextualREPS(3, n_context=2, gain=np.zeros((2, 3)))
    # no context: reduces to episodic REPS (contexts may be omitted)
    plain = ContextualREPS(3, n_context=0, seed=0)
    x = plain.ask(6)
    plain.tell(x, -np.sum(x ** 2, axis=1))
    assert plain.mean.shape == (3,)


def test_settings_are_validated():
    with pytest.raises(ValueError, match="epsilon"):
        EpisodicREPS(3, epsilon=0.0)
    with pytest.raises(ValueError, match="transform"):
        PoWER(3, transform="softmax")
    with pytest.raises(ValueError, match="cov_shrink_target"):
        EpisodicREPS(3, cov_shrink_target="identity")
    with pytest.raises(ValueError, match="cma_options must not set"):
        CMAES(3, cma_options={"seed": 3})
    with pytest.raises(ValueError, match="popsize"):
        CMAES(3, popsize=1)
    with pytest.raises(TypeError, match="n_context"):
        make_optimizer("contextual_reps", 3)


def test_make_optimizer_registry():
    assert sorted(OPTIMIZERS) == ["cmaes", "contextual_reps", "power", "reps"]
    for name, cls in OPTIMIZERS.items():
        assert cls.name == name
    assert isinstance(make_optimizer("REPS", 3), EpisodicREPS)
    with pytest.raises(ValueError) as err:
        make_optimizer("sac", 3)
    for known in OPTIMIZERS:
        assert known in str(err.value)


def test_reps_rejects_a_single_sample_without_changing_state():
    opt = EpisodicREPS(3, seed=0)
    before = opt.state_dict()
    with pytest.raises(ValueError, match="at least 2 rows"):
        opt.tell(np.zeros((1, 3)), [1.0])
    after = opt.state_dict()
    np.testing.assert_array_equal(after["memory_samples"], before["memory_samples"])
    assert after["n_iterations"] == 0
    reuse = EpisodicREPS(3, seed=0, n_reuse=2)
    reuse.tell(np.eye(3), [1.0, 2.0, 3.0])
    reuse.tell(np.ones((1, 3)), [4.0])  # one new sample is enough with a reused batch
    assert reuse.state_dict()["memory_returns"].tolist() == [1.0, 2.0, 3.0, 4.0]


def test_a_dual_without_a_finite_optimum_keeps_the_constraints_and_warns():
    """Contextual REPS with rbf features on 2 context dimensions (14 baseline features) and 16 samples:
    matching 14 feature means leaves the weights almost no freedom and the dual's minimum lies at
    infinity.  The unsolved weights broke the KL bound (up to 1.36 against 0.5) and the feature
    matching (up to 0.32) in 19 of 20 seeds, and were used silently (a fourth probe).  Now the update
    warns and steps from uniform weights towards them only as far as both constraints hold."""
    from promp_gym.rl.optimizers import kl_to_uniform

    repaired = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        o = ContextualREPS(2, seed=seed, n_context=2, features="rbf", epsilon=0.5)
        s = rng.normal(size=(16, 2))
        x = o.ask(16, s)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            o.tell(x, -np.sum(x ** 2, axis=1), s)
        p = o.last_weights
        phi = o._features((s - s.mean(0)) / s.std(0))
        assert kl_to_uniform(p) <= 0.5 * (1 + 1e-6)
        assert np.abs(phi.mean(0) - p @ phi).max() <= 1.001e-6 * (1 + np.abs(phi).max())   # (the tolerance, to round-off)
        if "repaired_fraction" in o.info:
            repaired += 1
            assert not o.info["dual_converged"] and 0 <= o.info["repaired_fraction"] < 1
            assert any("REPS dual not solved" in str(w.message) for w in caught)
    assert repaired >= 15


def test_reps_handles_huge_returns_and_leaves_its_state_on_a_failed_update():
    """An outlier of 1e155 overflowed np.std (weights uniform, eta inf); returns whose differences pass
    the float range failed inside numpy and, with sample reuse, left the bad batch in the memory, so
    every later update failed too."""
    o = EpisodicREPS(2, seed=0)
    x = o.ask(6)
    r = np.zeros(6)
    r[0] = 1e155
    o.tell(x, r)
    assert o.last_weights[0] == pytest.approx(0.61, abs=0.01) and math.isfinite(o.info["eta"])
    # equal huge returns: np.std overflowed and the fallback divided 0 by 0 ("must differ by less than the
    # float64 range, from 3e+200 to 3e+200"); they weigh the samples equally, as equal small ones do
    o = EpisodicREPS(2, seed=0)
    o.tell(o.ask(10), np.full(10, 3e200))
    np.testing.assert_allclose(o.last_weights, np.full(10, 0.1), rtol=1e-12)
    o = EpisodicREPS(2, seed=0, n_reuse=3)
    for opt in (o, make_optimizer("power", 2, seed=0)):
        mean, cov = opt.mean.copy(), opt.cov.copy()
        with pytest.raises(ValueError, match="returns must differ by less than the float64 range"):
            opt.tell(opt.ask(4), [1e308, -1e308, 0.0, 0.0])
        assert opt.n_iterations == 0
        np.testing.assert_array_equal(opt.mean, mean)
        np.testing.assert_array_equal(opt.cov, cov)
        opt.tell(opt.ask(4), [1.0, 2.0, 3.0, 4.0])
        assert opt.n_iterations == 1
    assert o._memory.x.shape == (4, 2)       # only the good batch was kept


@pytest.mark.parametrize("returns, match", [([np.nan, 1.0, 2.0], "returns must be finite"),
                                            ([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]], "non-empty 1-D array"),
                                            ([], "non-empty 1-D array")])
def test_reps_dual_weights_checks_its_returns(returns, match):
    # NaN gave uniform weights reported as converged, (3, 2) was flattened into 6 weights, [] divided by zero
    with pytest.raises(ValueError, match=match):
        reps_dual_weights(np.array(returns, dtype=float), 0.5)
    with pytest.raises(ValueError, match="not all zero"):
        kl_to_uniform([0.0, 0.0])


def test_contextual_mean_for_refuses_a_nan_context():
    o = ContextualREPS(2, seed=0, n_context=1)
    with pytest.raises(ValueError, match="context must be finite"):
        o.mean_for(np.array([np.nan]))


def test_power_rank_weights_are_the_documented_log_ranks():
    """``transform="rank"``: ``w_i = log(n + 1) - log(rank_i)`` over the selected rollouts, rank 1 the best;
    the update is the weighted average of their offsets (a mutation test: ``log(rank + 1)`` kept the
    rescaling-invariance test passing)."""
    opt = PoWER(2, seed=0, transform="rank", n_best=8)
    m0 = opt.mean.copy()
    xs = opt.ask(8)
    returns = np.arange(8.0)                      # the last sample is the best
    opt.tell(xs, returns)
    ranks = 8 - np.arange(8)
    w = np.log(9.0) - np.log(ranks)
    np.testing.assert_allclose(opt.mean, m0 + w @ (xs - m0) / w.sum(), rtol=0, atol=1e-12)


def test_power_rank_weights_give_tied_returns_one_weight_whatever_their_order():
    """Tied returns (the blow-up penalty, 0/1 successes) share their mean rank; a stable argsort ranked
    them by batch position, so telling the same rollouts in another order moved the mean by 0.41."""
    means = []
    for order in (np.arange(6), np.array([5, 2, 0, 4, 1, 3])):
        opt = PoWER(2, seed=0, transform="rank", n_best=6)
        m0 = opt.mean.copy()
        xs = opt.ask(6)
        r = np.array([1.0, 1, 1, 0, 0, -1])
        opt.tell(xs[order], r[order])
        means.append(opt.mean.copy())
    np.testing.assert_allclose(means[0], means[1], rtol=0, atol=1e-12)
    w = np.log(7.0) - np.log([2.0, 2, 2, 4.5, 4.5, 6])
    np.testing.assert_allclose(means[0], m0 + w @ (xs - m0) / w.sum(), rtol=0, atol=1e-12)


def test_reps_dual_says_converged_only_where_the_weights_match_the_features():
    """Features nearly as many as samples: L-BFGS-B reported success with eta near its lower bound while
    the weighted features missed their means by up to 70 times the tolerance, and the weights were used
    as converged (no repair, no warning; 25 of 60 random cases of a probe)."""
    rng = np.random.default_rng(3)
    unsolved = 0
    for _ in range(16):
        n = int(rng.integers(8, 30))
        m = int(rng.integers(n // 2, n - 1))
        phi = rng.normal(size=(n, m))
        r = rng.normal(size=n) * 100 + phi[:, 0] * 50
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            p, info = reps_dual_weights(r, 0.5, features=phi)
        tol = 1e-6 * (1 + np.abs(phi).max())
        assert np.abs(p @ phi - phi.mean(0)).max() <= tol * (1 + 1e-9)
        assert kl_to_uniform(p) <= 0.5 * (1 + 1e-6)
        assert info["dual_converged"] == (not caught)
        unsolved += not info["dual_converged"]
    assert unsolved >= 3


def test_the_entropy_bound_holds_with_equality_where_it_binds():
    """MORE's bound (``entropy_gamma``): where the weighted fit would lose more entropy than allowed, the
    new covariance has exactly ``H = gamma (H_old - H0) + H0`` (a mutation test: a wrong scale was caught
    only by a stochastic bandit test)."""
    from promp_gym.rl.optimizers import _entropy_bounded

    rng = np.random.default_rng(3)
    old = np.cov(rng.standard_normal((40, 5)), rowvar=False)
    new = 0.01 * old                               # a collapse the bound does not allow
    gamma, min_std = 0.8, 1e-3
    out = _entropy_bounded(new, old, gamma, min_std)
    h = lambda c: 0.5 * np.linalg.slogdet(c)[1]   # noqa: E731
    h0 = 5 * np.log(min_std)
    assert h(out) == pytest.approx(gamma * (h(old) - h0) + h0, abs=1e-10)
    np.testing.assert_allclose(out / out[0, 0], new / new[0, 0], rtol=1e-12)      # shape kept
    np.testing.assert_array_equal(_entropy_bounded(old, old, gamma, min_std), old)  # not binding: unchanged


def test_contextual_reps_with_rbf_features_solves_its_dual():
    """14 rbf features on 2 context dimensions, 60-120 samples per update: L-BFGS-B stopped at its
    iteration limit in 9 of these 30 updates, short of an optimum that exists, and the update was then
    repaired nearly to uniform weights (KL 0.0001-0.5, RuntimeWarning).  BFGS continues from where it
    stopped: every update meets the KL bound and converges, without a warning (seeds 7, 0, 1)."""
    rng = np.random.default_rng(7)
    dim, nc = 5, 2
    a, gain = rng.standard_normal(dim), rng.standard_normal((dim, nc))
    opt = ContextualREPS(dim, seed=0, n_context=nc, features="rbf", n_reuse=2)
    crng = np.random.default_rng(1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for _ in range(30):
            s = crng.uniform(-1, 1, (60, nc))
            th = opt.ask(60, s)
            opt.tell(th, -np.sum((th - (a + s @ gain.T)) ** 2, axis=1) - 50, s)
            assert opt.info["dual_converged"] and opt.info["kl"] == pytest.approx(0.5, abs=1e-5)


def test_a_failed_contextual_update_leaves_its_memory_as_it_was():
    """Like EpisodicREPS: returns spanning the float range fail the update, and the batch is not kept for
    reuse (it stayed in ContextualREPS's memory, so a retry counted it twice)."""
    opt = ContextualREPS(3, seed=0, n_context=1, n_reuse=3)
    s = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="returns must differ by less than the float64 range"):
        opt.tell(opt.ask(2, s), [1e308, -1e308], s)
    assert opt.n_iterations == 0 and opt._memory.x.shape == (0, 3)
    opt.tell(opt.ask(2, s), [1.0, 2.0], s)
    assert opt.n_iterations == 1 and opt._memory.x.shape == (2, 3)
