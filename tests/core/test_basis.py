"""Tests of promp_gym.core.basis: phase (Eq. 2.5), Gaussian / von Mises bases (Eq. 2.6-2.7).

Everything here is deterministic (no sampling), so the tolerances are either floating-point
round-off or the known truncation error of a finite-difference formula; each is stated where used.
"""
import numpy as np
import pytest

from promp_gym.core import GaussianBasis, VonMisesBasis, basis_from_config, phase

BASES = [
    pytest.param(GaussianBasis(10), id="gauss-K10"),
    pytest.param(GaussianBasis(25, width_factor=2.0), id="gauss-K25-wide"),
    pytest.param(GaussianBasis(6, width_factor=0.5), id="gauss-K6-narrow"),
    pytest.param(VonMisesBasis(8), id="vm-K8"),
    pytest.param(VonMisesBasis(12, width_factor=0.5), id="vm-K12-narrow"),
]


# ----------------------------------------------------------------------------- phase
def test_phase_is_speed_times_t_over_duration():
    t = np.array([0.0, 0.25, 0.5, 2.0])
    # Eq. 2.5 with zdot = speed / T; exact arithmetic on these binary fractions
    np.testing.assert_array_equal(phase(t, duration=2.0), t / 2.0)
    np.testing.assert_array_equal(phase(t, duration=2.0, speed=2.0), t)


@pytest.mark.parametrize("kwargs, name", [({"duration": 0.0}, "duration"), ({"duration": np.nan}, "duration"),
                                          ({"duration": "1"}, "duration"),
                                          ({"duration": 1.0, "speed": -1.0}, "speed")])
def test_phase_rejects_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        phase([0.1], **kwargs)


# ------------------------------------------------------------------- construction
def test_gaussian_centres_span_minus_2h_to_1_plus_2h():
    # basis.py: h is the *variance* of Eq. 2.6 and the centres are uniform on [-2h, 1 + 2h]
    for k, wf in [(10, 1.0), (30, 2.0), (5, 0.3)]:
        b = GaussianBasis(k, width_factor=wf)
        h = (wf / (k - 1)) ** 2                      # documented default width
        assert b.width == pytest.approx(h, rel=1e-15)
        assert b.centers.shape == (k,)
        assert b.centers[0] == pytest.approx(-2 * h, abs=1e-15)
        assert b.centers[-1] == pytest.approx(1 + 2 * h, abs=1e-15)
        np.testing.assert_allclose(np.diff(b.centers), (1 + 4 * h) / (k - 1), rtol=1e-12)
    # an explicit width overrides width_factor and moves the centres with it
    b = GaussianBasis(8, width=0.05)
    np.testing.assert_allclose(b.centers[[0, -1]], [-0.1, 1.1], rtol=0, atol=1e-15)


def test_von_mises_centres_are_uniform_on_the_period():
    b = VonMisesBasis(8)
    np.testing.assert_allclose(b.centers, np.arange(8) / 8, atol=1e-15)
    assert b.width == pytest.approx((2 * np.pi / 8) ** 2)


@pytest.mark.parametrize("basis", BASES)
def test_activations_are_normalised(basis):
    # Eq. 2.7: normalised activations sum to one at every phase, so every derivative sums to
    # zero.  Round-off only: derivatives reach ~1e3-1e4 (order 3), hence the scaled atol.
    z = np.linspace(0.0, 1.0, 201) if not basis.periodic else np.linspace(-1.3, 2.7, 401)
    phis = basis.all_derivatives(z, 3)
    assert phis[0].shape == (z.size, basis.n_basis)
    assert np.all(phis[0] >= 0)
    np.testing.assert_allclose(phis[0].sum(-1), 1.0, rtol=0, atol=1e-12)
    for k in (1, 2, 3):
        scale = np.abs(phis[k]).max()
        np.testing.assert_allclose(phis[k].sum(-1), 0.0, rtol=0, atol=1e-12 * scale)


def test_activation_peaks_follow_the_centres():
    # each interior function is largest at its own centre (guards against a sign / centre mix-up)
    b = GaussianBasis(10)
    inner = b.centers[1:-1]
    phi = b(inner)
    np.testing.assert_array_equal(np.argmax(phi, axis=1), np.arange(1, 9))
    vm = VonMisesBasis(7)
    np.testing.assert_array_equal(np.argmax(vm(vm.centers), axis=1), np.arange(7))


def test_narrow_basis_does_not_underflow():
    # midway between centres of a very narrow Gaussian the raw exponentials underflow to 0;
    # basis.py shifts the exponent by its maximum, so the normalised values stay finite
    b = GaussianBasis(5, width=1e-5)
    z = np.linspace(0, 1, 101)
    for k in range(4):
        assert np.all(np.isfinite(b(z, k)))
    np.testing.assert_allclose(b(z).sum(-1), 1.0, atol=1e-12)


# ------------------------------------------------------------------- derivatives
@pytest.mark.parametrize("basis", BASES)
@pytest.mark.parametrize("order", [1, 2, 3])
def test_analytic_derivative_matches_central_difference_of_lower_order(basis, order):
    # central difference with step e: truncation error e^2/6 * |phi^(order+2)|, which relative to
    # |phi^(order)| is ~ e^2 / h ~ 1e-10 / 1e-3 = 1e-7 for the narrowest basis here; round-off
    # ~ 1e-16 / e = 1e-11.  rtol 1e-5 (relative to the largest value) leaves two orders of
    # margin, while a missing term in the quotient rule gives O(1) errors.
    e = 1e-5
    z = np.linspace(0.02, 0.98, 97)
    fd = (basis(z + e, order - 1) - basis(z - e, order - 1)) / (2 * e)
    an = basis(z, order)
    scale = np.abs(an).max()
    np.testing.assert_allclose(an, fd, rtol=0, atol=1e-5 * scale)


@pytest.mark.parametrize("basis", BASES)
def test_third_derivative_matches_pure_finite_difference_of_values(basis):
    # independent of orders 1-2: the 4-point third difference of phi itself,
    # (f(z+2e) - 2f(z+e) + 2f(z-e) - f(z-2e)) / (2 e^3), truncation e^2/4 |phi^(5)| (~1e-4
    # relative for e = 1e-3 and h ~ 4e-3) and round-off 1e-16 / e^3 = 1e-7; rtol 1e-3.
    e = 1e-3
    z = np.linspace(0.05, 0.95, 37)
    f = lambda x: basis(x)  # noqa: E731
    fd = (f(z + 2 * e) - 2 * f(z + e) + 2 * f(z - e) - f(z - 2 * e)) / (2 * e ** 3)
    an = basis(z, 3)
    np.testing.assert_allclose(an, fd, rtol=0, atol=1e-3 * np.abs(an).max())


def test_call_and_all_derivatives_agree():
    b = GaussianBasis(9)
    z = np.linspace(0, 1, 11)
    ds = b.all_derivatives(z, 3)
    for k in range(4):
        np.testing.assert_array_equal(b(z, k), ds[k])
    # any input shape S gives S + (K,)
    assert b(np.zeros((2, 3))).shape == (2, 3, 9)


# ------------------------------------------------------------------- periodicity
@pytest.mark.parametrize("n_basis, width_factor", [(8, 1.0), (5, 2.0), (12, 0.4)])
def test_von_mises_basis_is_periodic(n_basis, width_factor):
    # values and derivatives at z and z + m agree up to round-off: cos(2 pi (z + m - c)) is
    # evaluated at a different argument, so ~1e-15 relative error amplified by the derivative
    # order -> atol 1e-10 relative to the largest value.
    b = VonMisesBasis(n_basis, width_factor=width_factor)
    z = np.linspace(0.0, 1.0, 53)
    ref = b.all_derivatives(z, 3)
    for shift in (1.0, -1.0, 3.0):
        other = b.all_derivatives(z + shift, 3)
        for k in range(4):
            np.testing.assert_allclose(other[k], ref[k], rtol=0, atol=1e-10 * np.abs(ref[k]).max())
    # and the end of the period meets its start (a stroke basis does not)
    for k in range(4):
        np.testing.assert_allclose(b(1.0, k), b(0.0, k), atol=1e-10 * np.abs(ref[k]).max())
    g = GaussianBasis(n_basis)
    assert not np.allclose(g(1.0), g(0.0), atol=1e-3)


# ------------------------------------------------------------------- domain checks
@pytest.mark.parametrize("z", [1.1, -0.05, [0.2, 1.5], np.nan])
def test_stroke_basis_rejects_phase_outside_domain(z):
    with pytest.raises(ValueError, match="z must"):
        GaussianBasis(10)(z)


def test_phase_tolerance_at_domain_ends():
    b = GaussianBasis(10)
    b([0.0, 1.0, 1.0 + 1e-12, -1e-12])   # round-off at the ends is accepted
    b(1.5, check=False)                   # internal callers may opt out of the check


def test_periodic_basis_accepts_any_real_phase_but_not_nan():
    b = VonMisesBasis(6)
    assert np.all(np.isfinite(b([-7.3, 12.1])))
    with pytest.raises(ValueError, match="z must be finite"):
        b([0.1, np.inf])


@pytest.mark.parametrize("cls", [GaussianBasis, VonMisesBasis])
@pytest.mark.parametrize("kwargs, name", [({"n_basis": 1}, "n_basis"), ({"n_basis": 2.5}, "n_basis"),
                                          ({"n_basis": True}, "n_basis"),
                                          ({"n_basis": 5, "width": -1.0}, "width"),
                                          ({"n_basis": 5, "width": "0.1"}, "width"),
                                          ({"n_basis": 5, "width_factor": 0.0}, "width_factor"),
                                          ({"n_basis": 5, "width_factor": "1.5"}, "width_factor must be a positive number")])
def test_bad_basis_arguments(cls, kwargs, name):
    with pytest.raises(ValueError, match=name):
        cls(**kwargs)


def test_bad_derivative_order():
    with pytest.raises(ValueError, match="derivative"):
        GaussianBasis(5)(0.5, derivative=4)


# ------------------------------------------------------------------- config
@pytest.mark.parametrize("basis", BASES)
def test_config_round_trip(basis):
    import json

    cfg = json.loads(json.dumps(basis.config()))      # JSON-serialisable
    other = basis_from_config(cfg)
    assert type(other) is type(basis) and other == basis
    z = np.linspace(0, 1, 17)
    np.testing.assert_array_equal(other(z, 2), basis(z, 2))


def test_basis_equality_distinguishes_settings():
    assert GaussianBasis(10) != GaussianBasis(11)
    assert GaussianBasis(10) != GaussianBasis(10, width_factor=2.0)
    assert GaussianBasis(8) != VonMisesBasis(8)


@pytest.mark.parametrize("cfg", [{"kind": "fourier", "n_basis": 3, "width": 1.0}, {"n_basis": 3}, "gaussian"])
def test_basis_from_config_rejects_unknown(cfg):
    with pytest.raises(ValueError, match="kind|config"):
        basis_from_config(cfg)
