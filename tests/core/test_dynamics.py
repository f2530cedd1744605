"""Tests of promp_gym.core.dynamics.LinearDynamics (the plant description of Eq. 2.27-2.28).

All checks are deterministic identities (exact or to round-off) except the noise-intensity check
against the via-point plant, whose tolerance is derived from its sample size.
"""
import numpy as np
import pytest

from promp_gym import LinearDynamics


def test_discretisation_is_euler_of_the_continuous_model():
    # Eq. 2.27: y' = (I + A dt) y + B dt u + c dt
    rng = np.random.default_rng(0)
    a, b, c = rng.standard_normal((4, 4)), rng.standard_normal((4, 2)), rng.standard_normal(4)
    dyn = LinearDynamics(a, b, c, dt=0.02)
    ad, bd, cd = dyn.discrete()
    np.testing.assert_allclose(ad, np.eye(4) + 0.02 * a, rtol=1e-15)
    np.testing.assert_allclose(bd, 0.02 * b, rtol=1e-15)
    np.testing.assert_allclose(cd, 0.02 * c, rtol=1e-15)
    assert dyn.n_state == 4 and dyn.n_control == 2 and dyn.is_time_invariant


def test_defaults():
    dyn = LinearDynamics(np.zeros((2, 2)), np.array([[0.0], [1.0]]))
    np.testing.assert_array_equal(dyn.c, np.zeros(2))
    np.testing.assert_array_equal(dyn.system_noise, np.zeros((1, 1)))
    assert dyn.dt == 0.01 and dyn.velocity == "forward"


@pytest.mark.parametrize("n_dof", [1, 3])
def test_double_integrator(n_dof):
    dyn = LinearDynamics.double_integrator(n_dof, dt=0.01, noise_std=4.0)
    d = n_dof
    ad, bd, cd = dyn.discrete()
    expected_a = np.eye(2 * d)
    expected_a[:d, d:] = 0.01 * np.eye(d)
    expected_b = np.vstack([np.zeros((d, d)), 0.01 * np.eye(d)])
    np.testing.assert_allclose(ad, expected_a, rtol=0, atol=1e-16)
    np.testing.assert_allclose(bd, expected_b, rtol=0, atol=1e-16)
    np.testing.assert_array_equal(cd, np.zeros(2 * d))
    # the intensity Sigma'_u of eps ~ N(0, Sigma'_u / dt) is noise_std^2 per DoF
    np.testing.assert_allclose(dyn.system_noise, 16.0 * np.eye(d))


def test_nonlinear_plant_is_linearised_online():
    calls = []

    def linearize(y, t):
        calls.append((np.copy(y), t))
        return np.array([[0.0, 1.0], [-np.cos(y[0]), 0.0]]), np.array([[0.0], [1.0]]), np.array([0.0, -9.81])

    dyn = LinearDynamics(np.zeros((2, 2)), np.array([[0.0], [1.0]]), dt=0.005, linearize=linearize)
    assert not dyn.is_time_invariant
    ad, bd, cd = dyn.discrete(np.array([np.pi, 0.0]), 0.3)
    assert len(calls) == 1 and calls[0][1] == 0.3
    np.testing.assert_allclose(ad, [[1.0, 0.005], [0.005, 1.0]], atol=1e-15)   # -cos(pi) = 1
    np.testing.assert_allclose(bd, [[0.0], [0.005]], atol=1e-16)
    np.testing.assert_allclose(cd, [0.0, -9.81 * 0.005], rtol=1e-15)


@pytest.mark.parametrize("kwargs, match", [
    ({"A": np.zeros((3, 3))}, r"A must have shape \(2, 2\)"),
    ({"dt": 0.0}, "dt must be a positive"),
    ({"dt": np.nan}, "dt must be a positive"),
    ({"system_noise": np.eye(2)}, r"system_noise must have shape \(1, 1\)"),
    ({"velocity": "central"}, "velocity must be"),
    ({"c": np.zeros(3)}, r"c must have shape \(2,\)"),
    ({"A": np.full((2, 2), np.nan)}, "A must be finite"),
    ({"c": [np.nan, 0.0]}, "c must be finite"),
    ({"B": np.ones(2)}, r"B must be a 2-D matrix, got shape \(2,\) \(for a column write B.reshape"),
    ({"dt": True}, "dt must be a positive"),
    ({"dt": "0.01"}, "dt must be a positive"),
    ({"dt": None}, "dt must be a positive"),
    ({"system_noise": -np.eye(1)}, "system_noise must be symmetric positive semi-definite, got smallest eigenvalue -1"),
    ({"system_noise": [[np.nan]]}, "system_noise must be finite"),
])
def test_bad_arguments_name_themselves(kwargs, match):
    args = {"A": np.zeros((2, 2)), "B": np.array([[0.0], [1.0]]), **kwargs}
    with pytest.raises(ValueError, match=match):
        LinearDynamics(**args)


def test_a_non_symmetric_noise_intensity_and_a_wrong_linearisation_are_refused():
    b = np.eye(2)
    with pytest.raises(ValueError, match="system_noise must be symmetric positive semi-definite, got a non-symmetric"):
        LinearDynamics(np.zeros((2, 2)), b, system_noise=[[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(TypeError, match="linearize must be a callable"):
        LinearDynamics(np.zeros((2, 2)), b, linearize="pendulum")
    dyn = LinearDynamics(np.zeros((2, 2)), b, linearize=lambda y, t: (np.eye(3), np.ones((3, 2)), np.zeros(3)))
    with pytest.raises(ValueError, match=r"linearize must return A \(2, 2\), B \(2, 2\) and c \(2,\)"):
        dyn.discrete(np.zeros(2), 0.0)


@pytest.mark.parametrize("args, match", [((0, 0.01), "n_dof must be a positive integer"),
                                         ((1, 0.01, -0.5), "noise_std must be a non-negative number")])
def test_double_integrator_names_bad_arguments(args, match):
    # n_dof = 0 built an empty model; noise_std = -0.5 became the variance 0.25
    with pytest.raises(ValueError, match=match):
        LinearDynamics.double_integrator(*args)


def test_via_point_plant_matches_its_dynamics_model():
    # the env's Euler step without noise is exactly (A_d, B_d) of dynamics_model() (round-off)
    import gymnasium as gym

    import promp_gym  # noqa: F401  (registers the env)

    env = gym.make("promp_gym/ViaPoint-v0", n_dof=2, noise_std=0.0).unwrapped
    dyn = env.dynamics_model()
    assert dyn.velocity == "forward" and dyn.dt == env.dt
    ad, bd, cd = dyn.discrete()
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    y = env.state_from_observation(obs)
    for _ in range(30):
        u = rng.uniform(-5, 5, 2)
        obs, *_ = env.step(u)
        y = ad @ y + bd @ u + cd
        np.testing.assert_allclose(env.state_from_observation(obs), y, rtol=1e-12, atol=1e-13)


def test_via_point_plant_noise_has_the_declared_intensity():
    # qdot' - qdot = dt (u + eps), eps ~ N(0, Sigma'_u / dt): with u = 0 the increments have
    # variance dt * Sigma'_u = 0.01 * 16 = 0.16.  20000 increments -> the sample variance has a
    # relative standard error sqrt(2 / N) = 1%; 5% is 5 SE.  Mean: 5 SE = 5 * 0.4 / sqrt(N).
    import gymnasium as gym

    import promp_gym  # noqa: F401

    env = gym.make("promp_gym/ViaPoint-v0").unwrapped
    noise = env.dynamics_model().system_noise[0, 0]
    inc = []
    for ep in range(200):
        obs, _ = env.reset(seed=ep)
        prev = obs[1]
        for _ in range(100):
            obs, *_ = env.step(np.zeros(1))
            inc.append(obs[1] - prev)
            prev = obs[1]
    inc = np.array(inc)
    n = inc.size
    assert abs(inc.mean()) < 5 * np.sqrt(env.dt * noise / n)
    assert inc.var(ddof=1) == pytest.approx(env.dt * noise, rel=0.05)
