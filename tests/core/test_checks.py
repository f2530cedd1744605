"""promp_gym.core.checks: the argument checks every module shares (their messages name the argument)."""
import numpy as np
import pytest

from promp_gym.core.checks import count, is_number, positive, seed


@pytest.mark.parametrize("x", [1, 0.5, -2.0, np.float32(0.25), np.int64(3), np.array(1.5), np.array(2)])
def test_numbers(x):
    assert is_number(x)


@pytest.mark.parametrize("x", [True, np.bool_(True), "1.5", None, float("nan"), np.inf, np.array([1.0]),
                               np.array(True), np.array("1"), 1 + 2j])
def test_not_numbers(x):
    assert not is_number(x)


def test_positive_names_the_argument_and_returns_a_float():
    assert positive("dt", np.array(0.01)) == 0.01 and isinstance(positive("dt", 2), float)
    assert positive("ridge", 0, allow_zero=True) == 0.0
    for bad in (0.0, -1.0, "0.1", True, float("nan"), None):
        with pytest.raises(ValueError, match=r"^dt must be a positive number, got "):
            positive("dt", bad)
    with pytest.raises(ValueError, match=r"^ridge must be a non-negative number, got -1"):
        positive("ridge", -1, allow_zero=True)


def test_count():
    assert count("n", np.int32(3)) == 3 and count("n", 0, minimum=0) == 0
    for bad, minimum, what in ((0, 1, "a positive integer"), (-1, 0, "a non-negative integer"),
                               (1, 2, "an integer >= 2"), (2.0, 1, "a positive integer"),
                               (True, 1, "a positive integer")):
        with pytest.raises(ValueError, match=f"n must be {what}"):
            count("n", bad, minimum)


def test_seed_refuses_negative_and_non_integer_seeds_naming_the_argument():
    """Every entry point takes a seed (DESIGN.md, Randomness).  A negative one would otherwise fail deep in
    ``np.random.default_rng`` with a message that names no argument, and 1.5 or True would run as 1."""
    assert seed(np.int64(7)) == 7 and type(seed(np.int64(7))) is int and seed(0) == 0
    assert seed(None, allow_none=True) is None
    for bad in (-1, np.int32(-3), 1.5, True, "3", None):
        with pytest.raises(ValueError, match=r"^episode_seed must be a non-negative integer, got "):
            seed(bad, name="episode_seed")
    with pytest.raises(ValueError, match=r"^seed must be a non-negative integer or None, got -2"):
        seed(-2, allow_none=True)
