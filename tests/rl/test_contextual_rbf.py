"""Localised ("rbf") context features (issue 5, point 5): the feature vector and its count, the
conditioned ProMP unchanged at zero gain, the refined policy file round trip, ContextualREPS on a
contextual bandit whose optimum changes only near one edge of the context range, bad arguments."""
import numpy as np
import pytest

from promp_gym.core.basis import normalised_gaussians
from promp_gym.core.promp import ContextualProMP
from promp_gym.experiments.hockey_rl import conditioned_policy
from promp_gym.policy import ProMPPolicy, context_feature_params, context_feature_vector, n_context_features
from promp_gym.rl import refine
from promp_gym.rl.optimizers import ContextualREPS

ENV_ID = "promp_gym/Hockey-v0"
FAST = {"max_settle_time": 0.3, "timestep": 0.002}
TABLE = {"low": [-30.0], "high": [30.0], "n_centres": 7, "width": 1.0}


@pytest.fixture(scope="module")
def rbf_and_linear():
    """The angle-conditioned hockey ProMP (demonstration seed 0) with rbf and with linear features."""
    rbf, _ = conditioned_policy(seed=0, context_features="rbf", env_kwargs=FAST)
    p = rbf.promp   # the fitted linear map is the first gain column (conditioned_policy)
    fitted = ContextualProMP(p.basis, p.n_dof, p.gain[:, :1], p.offset, p.weight_cov, p.duration)
    lin = ProMPPolicy(fitted, ENV_ID, env_kwargs=rbf.env_kwargs, context_dims=(0,), context_features="linear")
    return rbf, lin


def test_rbf_feature_vector_and_count():
    s = np.array([[0.0], [30.0], [-45.0], [7.0]])
    phi = context_feature_vector(s, "rbf", TABLE)
    assert phi.shape == (4, 8) and n_context_features(1, "rbf", TABLE) == 8
    np.testing.assert_array_equal(phi[:, 0], s[:, 0])          # the s column carries Eq. 2.23's map
    np.testing.assert_allclose(phi[:, 1:].sum(axis=1), 1.0, rtol=0, atol=1e-12)
    # centres every 10 degrees, standard deviation one spacing (10 degrees)
    g = np.exp(-0.5 * ((7.0 - np.linspace(-30, 30, 7)) / 10.0) ** 2)
    np.testing.assert_allclose(phi[3, 1:], g / g.sum(), rtol=1e-12)
    assert np.argmax(phi[0, 1:]) == 3 and phi[0, 7] < 0.005     # the +30 function barely reaches 0
    # beyond the range the edge function tends to 1 (corrections extrapolate as constants)
    assert 0.85 < phi[2, 1] < context_feature_vector([-90.0], "rbf", TABLE)[1] and \
        context_feature_vector([-90.0], "rbf", TABLE)[1] > 0.998
    np.testing.assert_allclose(phi[0], context_feature_vector(s[0], "rbf", TABLE))   # single context
    # 2-D contexts: a normalised tensor-product grid of n_centres**2 functions after [s1, s2]
    p2 = {"low": [-1.0, 0.0], "high": [1.0, 2.0], "n_centres": 3, "width": 0.5}
    phi2 = context_feature_vector(np.array([[0.3, 1.7]]), "rbf", p2)
    assert phi2.shape == (1, 2 + 9) and n_context_features(2, "rbf", p2) == 11
    b1 = normalised_gaussians(0.3, [-1, 0, 1], 0.5)
    b2 = normalised_gaussians(1.7, [0, 1, 2], 0.5)
    np.testing.assert_allclose(phi2[0, 2:], np.outer(b1, b2).ravel(), rtol=1e-12)
    # defaults: 7 centres, width 1; scalars broadcast over the dimensions
    assert context_feature_params("rbf", 2, {"low": 0, "high": 1}) == {
        "low": [0.0, 0.0], "high": [1.0, 1.0], "n_centres": 7, "width": 1.0}


@pytest.mark.parametrize("params, word", [
    (None, "context_feature_params"), ({"low": -30}, "context_feature_params"),
    ({"low": -30, "high": 30, "centres": 5}, "context_feature_params"),
    ({"low": 30, "high": -30}, "low < high"), ({"low": 5, "high": 5}, "low < high"), ({"low": -30, "high": float("nan")}, "low < high"),
    ({"low": [-30, 0], "high": 30}, "'low' and 'high'"),
    ({"low": -30, "high": 30, "n_centres": 1}, "n_centres"), ({"low": -30, "high": 30, "n_centres": 2.5}, "n_centres"),
    ({"low": -30, "high": 30, "width": 0}, "width"), ({"low": -30, "high": 30, "width": "wide"}, "width"),
])
def test_bad_rbf_parameters_name_the_argument(params, word):
    with pytest.raises(ValueError, match=word):
        context_feature_vector(np.zeros((1, 1)), "rbf", params)


def test_bad_arguments_elsewhere_name_the_argument(rbf_and_linear):
    rbf, _ = rbf_and_linear
    with pytest.raises(ValueError, match="context_feature_params apply to context_features='rbf' only"):
        context_feature_vector(np.zeros((1, 1)), "quadratic", TABLE)
    with pytest.raises(ValueError, match="context_features"):
        n_context_features(1, "rbf2")
    with pytest.raises(ValueError, match="context_feature_params"):
        ProMPPolicy(rbf.promp, ENV_ID, context_dims=(0,), context_features="rbf")
    with pytest.raises(ValueError, match="8 context inputs"):
        ProMPPolicy(rbf.promp, ENV_ID, context_dims=(0,), context_features="rbf",
                    context_feature_params={**TABLE, "n_centres": 5})
    for kwargs, word in (({"rbf_centres": 1}, "rbf_centres"), ({"rbf_width": -1.0}, "rbf_width"),
                         ({"features": "spline"}, "features"), ({"entropy_gamma": 1.5}, "entropy_gamma"),
                         ({"entropy_gamma": 0.0}, "entropy_gamma")):
        with pytest.raises(ValueError, match=word):
            ContextualREPS(3, n_context=1, **kwargs)
    with pytest.raises(TypeError, match="residual_dof"):
        ContextualREPS(3, n_context=1, residual_dof=1)


def test_zero_rbf_gain_is_the_conditioned_promp(rbf_and_linear):
    """With zero gain columns for the radial bases the rbf policy executes the linearly conditioned
    ProMP (Eq. 2.23) for every context, inside and outside the table range (round-off only)."""
    rbf, lin = rbf_and_linear
    assert rbf.promp.gain.shape == (lin.promp.gain.shape[0], 8)
    np.testing.assert_array_equal(rbf.promp.gain[:, 1:], 0.0)
    for s in (-30.0, -12.5, 0.0, 19.0, 30.0, 41.0):
        a, b = rbf.promp_for_context([s]), lin.promp_for_context([s])
        np.testing.assert_allclose(a.weight_mean, b.weight_mean, rtol=0, atol=1e-12)
        # (the linear policy's ContextualProMP re-projected the same covariance: equal to round-off)
        np.testing.assert_allclose(a.weight_cov, b.weight_cov, rtol=1e-10, atol=1e-18)
        np.testing.assert_allclose(a.weight_mean, rbf.promp.gain[:, 0] * s + rbf.promp.offset, rtol=0, atol=1e-12)
    assert rbf.context_feature_params == TABLE


def test_refined_rbf_policy_saves_and_loads_identically(rbf_and_linear, tmp_path):
    """Seed 2, 2 updates of 2 episodes: the refined rbf policy keeps its feature settings, and its file
    loads back with the same context map and the same primitive for every context."""
    rbf, _ = rbf_and_linear
    res = refine(rbf, algorithm="contextual_reps", episodes=4, batch_size=2, eval_every=2, eval_episodes=2, seed=2,
                 n_components=8, progress=False, optimizer_kwargs={"entropy_gamma": 0.99})
    ref = res.policy
    assert ref.context_features == "rbf" and ref.context_feature_params == TABLE
    assert res.provenance["context_feature_params"] == TABLE
    assert not np.allclose(ref.promp.gain[:, 1:], 0.0)       # the refinement moved the rbf columns
    path = str(tmp_path / "rbf.npz")
    ref.save(path)
    meta = ProMPPolicy.read_metadata(path)
    assert meta["context"] == {"dims": [0], "features": "rbf", "params": TABLE}
    loaded = ProMPPolicy.load(path)
    assert loaded.context_features == "rbf" and loaded.context_feature_params == TABLE
    np.testing.assert_array_equal(loaded.promp.gain, ref.promp.gain)
    np.testing.assert_array_equal(loaded.promp.offset, ref.promp.offset)
    for s in (-30.0, 3.0, 30.0):
        np.testing.assert_array_equal(loaded.promp_for_context([s]).weight_mean, ref.promp_for_context([s]).weight_mean)
        np.testing.assert_allclose(loaded.promp_for_context([s]).weight_cov, ref.promp_for_context([s]).weight_cov,
                                   rtol=1e-10, atol=1e-18)


def _edge_bandit(seed, entropy_gamma, features="linear", context_map="rbf", updates=50):
    """theta*(s) = c0 + e b_7(s): the optimum differs from c0 only near s = +30 (b_7 the +30 function)."""
    rng = np.random.default_rng(4)
    c0, e = rng.uniform(-1, 1, 3), np.array([3.0, -4.0, 2.5])

    def target(s):
        return c0 + np.outer(context_feature_vector(np.asarray(s)[:, None], "rbf", TABLE)[:, -1], e)

    params = TABLE if context_map == "rbf" else None
    n_feat = n_context_features(1, context_map, params)
    opt = ContextualREPS(3, n_context=n_feat, seed=seed, epsilon=0.5, n_reuse=2, entropy_gamma=entropy_gamma,
                         features=features)
    ctx = np.random.default_rng(12)
    for _ in range(updates):
        s = ctx.uniform(-30, 30, 40)
        phi = context_feature_vector(s[:, None], context_map, params)
        x = opt.ask(40, phi)
        opt.tell(x, -np.sum((x - target(s)) ** 2, axis=1), phi)
    grid = np.linspace(-30, 30, 13)
    err = np.linalg.norm(opt.mean_for(context_feature_vector(grid[:, None], context_map, params)) - target(grid),
                         axis=1)
    return err, target(grid), c0


def test_contextual_reps_with_rbf_features_solves_a_bandit_localised_at_one_edge():
    """Seed 0, 50 updates of 40 samples, epsilon 0.5, 2 batches reused, entropy bound gamma 0.99: the
    upper-level mean is within 0.2 of theta*(s) at every grid context (measured 0.06-0.23 for seeds
    0-4; without the entropy bound 0.37-2.5: the search covariance collapses to std 0.002-0.006
    first).  No policy quadratic in s gets within 0.3 there (least-squares fit's worst error 0.32)."""
    err, target, c0 = _edge_bandit(0, 0.99)
    assert np.linalg.norm(target - c0, axis=1)[:5].max() < 0.05 < np.linalg.norm(target[-1] - c0) - 3
    assert err.max() < 0.2, err
    grid = np.linspace(-30, 30, 13)
    design = np.stack([np.ones_like(grid), grid, grid ** 2], 1)
    quad = np.linalg.lstsq(design, target, rcond=None)[0]
    assert np.linalg.norm(design @ quad - target, axis=1).max() > 0.3


def test_entropy_bound_keeps_the_search_from_collapsing():
    """The same bandit without the bound ends with a worse mean (seed 0: worst error > 1)."""
    err, _, _ = _edge_bandit(0, None)
    assert err.max() > 1.0


def test_rbf_baseline_features_of_contextual_reps():
    """``features="rbf"``: [s, b(s) without the last function] of the standardised contexts over their
    range; a localised baseline absorbs a step of the return over the context."""
    opt = ContextualREPS(2, n_context=1, seed=0, features="rbf", rbf_centres=5, rbf_width=1.0)
    cz = np.linspace(-1.5, 2.5, 9)[:, None]
    f = opt._features(cz)
    assert f.shape == (9, 1 + 4)
    full = normalised_gaussians(cz[:, 0], np.linspace(-1.5, 2.5, 5), 1.0)
    np.testing.assert_allclose(f[:, 1:], full[:, :-1], rtol=1e-12)
    # a return with a step of 20 over the context (s > 15): the baseline should absorb it, so that the
    # samples with s > 15 (a quarter of them) keep their weight share (seed 0, measured for seeds 0-2:
    # rbf 0.16-0.25 of the weight, quadratic 0.08-0.16, linear 0.001-0.06)
    rng = np.random.default_rng(0)
    s = rng.uniform(-30, 30, (80, 1))
    x = rng.standard_normal((80, 2))
    hi = s[:, 0] > 15
    r = -np.sum(x ** 2, axis=1) - 20.0 * hi
    share = {}
    for feats in ("linear", "quadratic", "rbf"):
        o = ContextualREPS(2, n_context=1, seed=0, features=feats)
        o.tell(x, r, s)
        share[feats] = float(o.last_weights[hi].sum())
    assert share["linear"] < 0.05 and share["quadratic"] < share["rbf"] and share["rbf"] > 0.15, share


def test_entropy_bound_holds_and_the_settings_survive_a_checkpoint():
    """After every update H(new) >= gamma (H(old) - H0) + H0 (H0 at min_std, entropies up to the same
    constant); the new settings round-trip through state_dict (seed 1)."""
    from promp_gym.rl.optimizers import optimizer_from_state

    opt = ContextualREPS(4, n_context=2, seed=1, entropy_gamma=0.9, min_std=0.01, features="rbf", rbf_centres=4,
                         rbf_width=0.8, residual_dof=True)
    rng = np.random.default_rng(1)
    h = lambda c: 0.5 * np.linalg.slogdet(c)[1]  # noqa: E731
    h0 = 4 * np.log(0.01)
    for _ in range(5):
        c = rng.uniform(-1, 1, (20, 2))
        x = opt.ask(20, c)
        old = opt.cov
        opt.tell(x, -np.sum(x ** 2, axis=1), c)
        assert h(opt.cov) >= 0.9 * (h(old) - h0) + h0 - 1e-9
    back = optimizer_from_state(opt.state_dict())
    assert (back.entropy_gamma, back.rbf_centres, back.rbf_width, back.residual_dof, back.features) == (
        0.9, 4, 0.8, True, "rbf")
    np.testing.assert_array_equal(back.cov, opt.cov)
    c = rng.uniform(-1, 1, (3, 2))
    np.testing.assert_array_equal(back.ask(3, c), opt.ask(3, c))
