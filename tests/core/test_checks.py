"""promp_gym.core.checks: the argument checks every module shares (their messages name the argument)."""
import numpy as np
import pytest

from promp_gym.core.checks import count, is_number, positive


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
