"""Which bounds the covariance holds fixed (``uncertainty.held``): IPOPT's multipliers decide, not the
distance alone.

An interior-point solution leaves a binding bound at a distance ``d`` with multiplier ``lam``, ``d lam``
about the final barrier mu. With mu = 1e-8: a bound that binds with ``lam = 3e-3`` sits ``3.3e-6``
from the value (outside a 1e-6 tolerance), one that does not bind with ``lam = 1e-5`` sits 1e-3 away.
"""

import numpy as np
import pytest

from edsvs_opt.reconstruction.uncertainty import held

MU = 1e-8


def test_a_binding_bound_a_few_barrier_widths_away_is_held():
    lam = np.array([3e-3, -3e-3])  # IPOPT's sign: upper bound positive, lower negative
    v = np.array([1.0 - MU / 3e-3, MU / 3e-3])  # 3.3e-6 inside [0, 1]
    assert np.all(held(v, np.zeros(2), np.ones(2), lam))
    assert not np.any(held(v, np.zeros(2), np.ones(2)))  # by the distance alone: free


def test_a_bound_that_does_not_bind_is_free():
    lam = np.array([1e-5, -1e-5])
    v = np.array([1.0 - MU / 1e-5, MU / 1e-5])  # 1e-3 inside
    assert not np.any(held(v, np.zeros(2), np.ones(2), lam))


def test_a_value_on_its_bound_is_held_whatever_its_multiplier():
    v = np.array([1.0, 0.0, 5.0 + 1e-6])  # the last on its bound to 1e-6 relative
    lo, hi = np.array([0.0, 0.0, -np.inf]), np.array([1.0, 1.0, 5.0])
    assert np.all(held(v, lo, hi, np.zeros(3)))
    assert np.all(held(v, lo, hi))


@pytest.mark.parametrize("lam", [1e3, -1e3])
def test_an_unbounded_value_is_never_held(lam):
    inf = np.array([np.inf])
    assert not held(np.array([0.0]), -inf, inf, np.array([lam]))[0]


def test_interior_values_with_small_multipliers_stay_free():
    v = np.linspace(0.1, 0.9, 5)
    assert not np.any(held(v, np.zeros(5), np.ones(5), np.full(5, 1e-9)))
