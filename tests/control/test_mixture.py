"""Mixture of model-free primitives with time offsets (thesis Sec. 3.3.7, Eq. 3.26-3.29)."""
import numpy as np
import pytest
from scipy.stats import multivariate_normal, norm

from _double_integrator import DT, HORIZON, demonstrations, plant_noise, simulate
from promp_gym.control.mixture import PrimitiveMixture, estimate_offsets, offset_samples
from promp_gym.control.model_free import ModelFreeController, ModelFreeProMP
from promp_gym.core.basis import GaussianBasis

GRID = np.round(np.arange(-0.2, 0.2001, 0.02), 10)     # offsets in seconds; contains +-0.1


@pytest.fixture(scope="module")
def primitives():
    """Primitive 0 rises to ~1, primitive 1 is its mirror image (30 demonstrations each, seed 0)."""
    states, actions = demonstrations(30, seed=0)
    return [ModelFreeProMP.fit(states, actions, dt=DT, n_basis=20),
            ModelFreeProMP.fit(-states, -actions, dt=DT, n_basis=20)]


def _shifted(states, steps):
    """Trajectories ``steps`` late (> 0: the start is held) or early (< 0: the end is held)."""
    if steps >= 0:
        return np.concatenate([np.repeat(states[:, :1], steps, 1), states[:, :states.shape[1] - steps]], 1)
    k = -steps
    return np.concatenate([states[:, k:], np.repeat(states[:, -1:], k, 1)], 1)


@pytest.mark.parametrize("delay_steps, true_offset", [(10, -0.1), (-10, 0.1)])
def test_selects_the_right_primitive_and_recovers_a_known_offset(primitives, delay_steps, true_offset):
    """Fresh demonstrations of primitive 1 (seed 11), 0.1 s late or early, are observed step by step.

    z(t) = t + b (Eq. 3.26): a movement 0.1 s late has b = -0.1.  From t = 0.4 s on every
    episode is attributed to primitive 1 (measured: from 0.35 s late, 0.14 s early); at the end
    the median selected offset is the true one (measured -0.10 and +0.10 on the 0.02 s grid,
    92% and 84% of the episodes within 0.04 s).
    """
    observed = _shifted(-demonstrations(50, seed=11)[0], delay_steps)
    mix = PrimitiveMixture(primitives, offsets=[GRID, GRID])
    chosen = []
    for t in range(HORIZON):
        mix.act(observed[:, t], t)
        chosen.append(mix.selected_primitive.copy())
    assert np.all(np.array(chosen[40:]) == 1)
    assert np.median(mix.selected_offset) == pytest.approx(true_offset, abs=0.021)
    assert np.mean(np.abs(mix.selected_offset - true_offset) <= 0.041) >= 0.75
    assert mix.scores.shape == (50, 2, len(GRID))


def test_estimate_offsets_finds_the_delay(primitives):
    observed = _shifted(-demonstrations(20, seed=12)[0], 10)
    b = estimate_offsets(primitives[1], observed, GRID)
    assert b.shape == (20,) and np.median(b) == pytest.approx(-0.1, abs=0.021)


def test_estimate_offsets_reads_the_timing_from_the_sensor_channels():
    """``estimate_offsets`` scores the whole observable state ``[q, qdot, s]`` of a primitive with sensors.  A
    primitive whose sensor channel is a precise clock, s = sin(2 pi t) + 0.02 noise (seed 100), observed with
    the states on time (seed 12) but the sensor readings (seed 112) 0.1 s late or early: the median estimate
    is the sensors' offset, -0.1 or +0.1 s on the 0.02 s grid (measured exactly), and 0 without a shift."""
    t = np.arange(HORIZON + 1) * DT

    def clock(n, seed, delay_steps=0):
        noise = 0.02 * np.random.default_rng(seed).standard_normal((n, HORIZON + 1))
        return (np.sin(2 * np.pi * (t - delay_steps * DT)) + noise)[..., None]

    states, actions = demonstrations(30, seed=0)
    p = ModelFreeProMP.fit(states, actions, sensors=clock(30, 100), dt=DT, n_basis=20)
    observed = demonstrations(20, seed=12)[0]
    for delay_steps, offset in ((0, 0.0), (10, -0.1), (-10, 0.1)):
        b = estimate_offsets(p, observed, GRID, sensors=clock(20, 112, delay_steps))
        assert np.median(b) == pytest.approx(offset, abs=0.021), (delay_steps, b)


def test_log_likelihoods_are_the_gaussian_log_densities_of_eq_3_28(primitives):
    """Eq. 3.28: ``log p(y_t | b_i; theta_j)`` is the full Gaussian log-density (normaliser included, so that
    primitives of different spread compare fairly) of ``[q, qdot]`` under primitive j's state distribution at
    the phase of ``t dt + b_i``, with covariance Sigma + Lambda + Sigma_y; checked against scipy (rel 1e-9)."""
    offsets = np.array([-0.1, 0.0, 0.1])
    mix = PrimitiveMixture(primitives, offsets=[offsets, offsets])
    y, t = np.array([[0.2, 1.0]]), 30
    ll = mix.log_likelihoods(y, t)
    for j, p in enumerate(primitives):
        for i, b in enumerate(offsets):
            ctl = ModelFreeController(p, time_offset=b)
            mean, cov = p.state_distribution(ctl.phases())
            c = cov[t, :2, :2] + ctl.regularization + np.diag(p.observation_noise[:2])
            assert ll[0, j, i] == pytest.approx(multivariate_normal.logpdf(y[0], mean[t, :2], c), rel=1e-9)


def test_closed_loop_commits_to_one_primitive_and_reproduces_it(primitives):
    """Acting from the common start, each episode settles on one primitive and ends inside that
    primitive's band (the mirror-symmetric pair is chosen about equally often)."""
    mix = PrimitiveMixture(primitives, offset_std=0.05, n_offsets=7, seed=0)
    rng = np.random.default_rng(0)
    states, _ = simulate(lambda y, t: mix.act(y, t, rng=rng), 400, plant_noise(400, 3))
    sel = mix.selected_primitive
    assert 0.3 <= sel.mean() <= 0.7, sel.mean()
    z = np.arange(HORIZON + 1) / HORIZON
    inside = []
    for j, p in enumerate(primitives):
        mean, cov = p.state_distribution(z)
        std = np.sqrt(cov[:, 0, 0])
        x = states[sel == j][:, z >= 0.5, 0]
        inside.append(np.mean(np.abs(x - mean[z >= 0.5, 0]) <= 2 * std[z >= 0.5]))
    assert min(inside) >= 0.85, inside
    assert mix.correction_fraction <= 0.05
    assert mix.last_correction_weight.shape == (400,)


def test_single_primitive_without_offsets_is_its_controller(primitives):
    p = primitives[0]
    mix = PrimitiveMixture([p], offset_std=0.0)
    ctl = ModelFreeController(p)
    assert mix.offsets.shape == (1, 1) and mix.offsets[0, 0] == 0.0
    y = np.array([[0.0, 0.0], [0.01, 0.1]])
    for t in range(3):
        np.testing.assert_allclose(mix.act(y, t, deterministic=True), ctl.act(y, t, deterministic=True), rtol=1e-12)
    assert np.all(mix.selected_primitive == 0) and np.all(mix.selected_offset == 0.0)
    # a single state works too
    assert mix.act(y[0], 0, deterministic=True).shape == (1,)


def test_memory_zero_is_eq_3_29_on_the_current_state(primitives):
    mix = PrimitiveMixture(primitives, offsets=[GRID, GRID], memory=0.0)
    observed = -demonstrations(5, seed=13)[0]
    for t in range(40):
        mix.act(observed[:, t], t)
    ll = mix.log_likelihoods(observed[:, 39], 39)
    best = ll.reshape(5, -1).argmax(axis=1)
    np.testing.assert_array_equal(np.ravel_multi_index((mix.selected_primitive, mix.selected_offset_index),
                                                       mix.offsets.shape), best)


def test_t_zero_starts_a_new_history(primitives):
    mix = PrimitiveMixture(primitives, offsets=[GRID, GRID])
    up = demonstrations(3, seed=14)[0]
    for t in range(60):
        mix.act(-up[:, t], t)
    assert np.all(mix.selected_primitive == 1)
    for t in range(60):
        mix.act(up[:, t], t)                      # t = 0 cleared the mirrored history
    assert np.all(mix.selected_primitive == 0)
    with pytest.raises(ValueError, match="reset"):
        mix.act(up[:2, 60], 60)
    mix.reset()
    mix.act(up[:2, 0], 0)


def test_offset_samples_are_quantiles_of_the_prior():
    """Eq. 3.27-3.28: the L offsets are the midpoint quantiles ``mu_b + sigma_b Phi^-1((i + 1/2) / L)`` of the
    prior, so the sum of Eq. 3.28 weighs them equally (exact to 1e-12); a single offset when sigma_b = 0."""
    b = offset_samples(0.05, 0.1, 11)
    np.testing.assert_allclose(b, 0.05 + 0.1 * norm.ppf((np.arange(11) + 0.5) / 11), atol=1e-12)
    assert b.shape == (11,) and b[5] == pytest.approx(0.05)
    np.testing.assert_allclose(b - 0.05, -(b[::-1] - 0.05), atol=1e-12)
    assert 0.08 < b.std() < 0.1
    np.testing.assert_array_equal(offset_samples(0.2, 0.0, 9), [0.2])


def test_bad_input_raises_errors_that_name_the_argument(primitives):
    with pytest.raises(ValueError, match="offset_std"):
        PrimitiveMixture(primitives, offset_std=-0.1)
    with pytest.raises(ValueError, match="offset_mean"):
        PrimitiveMixture(primitives, offset_mean=[0.0, 0.1, 0.2])
    # cast before: True was an offset of 1 s
    with pytest.raises(ValueError, match=r"offset_mean must be a number or one number per primitive \(2\), got True"):
        PrimitiveMixture(primitives, offset_mean=True)
    with pytest.raises(ValueError, match=r"offset_mean must be a finite number of seconds, got True"):
        offset_samples(True, 0.1, 3)
    with pytest.raises(ValueError, match="n_offsets"):
        PrimitiveMixture(primitives, n_offsets=0)
    with pytest.raises(ValueError, match="memory"):
        PrimitiveMixture(primitives, memory=1.5)
    with pytest.raises(ValueError, match="offsets are given explicitly: leave out offset_std, n_offsets"):
        PrimitiveMixture(primitives, offset_std=0.2, n_offsets=5, offsets=[[0.0], [0.0, 0.1]])   # (ignored)
    with pytest.raises(ValueError, match="memory must be a number in"):    # (float("a") crashed)
        PrimitiveMixture(primitives, memory="a")
    with pytest.raises(ValueError, match="deterministic must be True or False"):   # ("no" meant yes)
        PrimitiveMixture(primitives).act(np.zeros(primitives[0].n_state), 0, deterministic="no")
    with pytest.raises(ValueError, match="offsets"):
        PrimitiveMixture(primitives, offsets=[GRID])
    with pytest.raises(ValueError, match="time_offset"):
        PrimitiveMixture(primitives, time_offset=0.1)
    with pytest.raises(TypeError, match="primitives"):
        PrimitiveMixture(primitives[0])
    states, actions = demonstrations(3, seed=0)
    two = ModelFreeProMP.fit(np.concatenate([states, states], 2), np.concatenate([actions, actions], 2),
                             dt=DT, n_basis=5)
    with pytest.raises(ValueError, match=r"primitives\[1\]"):
        PrimitiveMixture([primitives[0], two])
    mix = PrimitiveMixture(primitives)
    with pytest.raises(ValueError, match="y must have shape"):
        mix.act(np.zeros(3), 0)
    with pytest.raises(ValueError, match="candidates"):
        estimate_offsets(primitives[0], states, [])
    with pytest.raises(ValueError, match="states"):
        estimate_offsets(primitives[0], states[:, :, :1], GRID)


def test_the_mixture_steps_every_primitive_with_one_dt_and_ragged_offset_input_is_named(primitives):
    """A primitive recorded every 0.02 s beside one at 0.01 s ran at twice the speed: each controller
    took its own primitive's dt, not the first's as documented; ragged trajectories given to
    estimate_offsets failed in numpy (a fifth probe)."""
    states, actions = demonstrations(30, seed=0)
    coarse = ModelFreeProMP.fit(states[:, ::2], actions[:, ::2], dt=2 * DT, n_basis=20)
    mix = PrimitiveMixture([primitives[0], coarse], horizon=HORIZON)
    assert mix.dt == DT and {c.dt for row in mix.controllers for c in row} == {DT}
    np.testing.assert_allclose(mix.controllers[1][0].phases(), mix.controllers[0][0].phases(), rtol=0, atol=1e-12)
    ragged = [states[0], states[1][:-20]]
    with pytest.raises(ValueError, match="states must be one .* trajectories of equal length"):
        estimate_offsets(primitives[0], ragged, GRID)


def test_the_action_is_that_of_the_selected_offsets_controller(primitives):
    """The mixture acted with the primitive's first offset whatever offset it had selected."""
    p = primitives[0]
    mix = PrimitiveMixture([p], offsets=[[0.0, 0.1]])
    ctls = [ModelFreeController(p, time_offset=b) for b in (0.0, 0.1)]
    observed = _shifted(demonstrations(6, seed=21)[0], -10)       # 0.1 s early
    for t in range(30):
        u = mix.act(observed[:, t], t, deterministic=True)
    i = mix.selected_offset_index
    assert np.any(i == 1), i
    expected = np.where(i[:, None] == 1, ctls[1].act(observed[:, 29], 29, deterministic=True),
                        ctls[0].act(observed[:, 29], 29, deterministic=True))
    np.testing.assert_allclose(u, expected, rtol=1e-12)


def test_estimate_offsets_maximises_the_gaussian_log_density_including_its_normaliser():
    """Scoring without log det Sigma picked the offset where the primitive is widest for a trajectory at its mean."""
    k = 8
    cov = np.diag(np.r_[np.linspace(1e-3, 1.0, k), np.full(k, 0.1)])   # the spread grows along the movement
    p = ModelFreeProMP(1, 1, np.zeros(2 * k), cov, GaussianBasis(k), GaussianBasis(k))
    observed = np.zeros((1, HORIZON + 1, 2))
    cands = np.array([0.3, 0.0])
    scores = []
    for b in cands:
        z = np.clip((np.arange(HORIZON + 1) * DT + b) / p.duration, 0.0, 1.0)
        mean, c = p.state_distribution(z)
        c = c[:, :2, :2] + np.diag([1e-6, 1e-4])
        scores.append(sum(multivariate_normal(mean[t, :2], c[t]).logpdf(observed[0, t]) for t in range(len(z))))
    assert cands[np.argmax(scores)] == 0.0
    np.testing.assert_array_equal(estimate_offsets(p, observed, cands, dt=DT), [cands[np.argmax(scores)]])
