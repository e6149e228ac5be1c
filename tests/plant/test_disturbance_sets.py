"""Bounded disturbance sets (doa.plant.disturbances) against enumeration of their box's vertices."""

from __future__ import annotations

import itertools

import numpy as np

from doa.plant.disturbances import DisturbanceSet, combine


def vertices(s):
    """Every ``E w`` at a vertex of the box, (2^q, n)."""
    return np.array([s.E @ np.array(w) for w in itertools.product(*zip(s.lo, s.hi, strict=True))])


def _set(seed, n=3, q=2, name="gust"):
    rng = np.random.default_rng(seed)
    return DisturbanceSet(name, rng.normal(size=(n, q)), -rng.uniform(0.1, 1.0, q), rng.uniform(0.1, 1.0, q),
                          f"set {seed}")


def test_range_support_and_worst_equal_vertex_enumeration():
    s = _set(0)
    V = vertices(s)
    rng = np.random.default_rng(1)
    for c in rng.normal(size=(20, 3)):
        vals = V @ c
        assert np.allclose(s.range(c), (vals.min(), vals.max()), rtol=1e-12, atol=1e-15)
        assert np.isclose(c @ s.E @ s.worst(c), vals.max(), rtol=1e-12)
    Y = rng.normal(size=(3, 7))
    np.testing.assert_allclose(s.support(Y), (V @ Y).max(axis=0), rtol=1e-12)
    assert s.q == 2


def test_combine_is_the_sum_of_the_sets():
    a, b = _set(2, name="gust"), _set(3, q=1, name="wave")
    both = combine([a, b])
    assert both.name == "gust+wave" and both.q == 3 and both.description == "set 2; set 3"
    rng = np.random.default_rng(4)
    for c in rng.normal(size=(10, 3)):
        lo = a.range(c)[0] + b.range(c)[0]
        hi = a.range(c)[1] + b.range(c)[1]
        assert np.allclose(both.range(c), (lo, hi), rtol=1e-12)
    assert combine([a]) is a


def test_zero_scaled_and_dict():
    s = _set(5)
    assert not s.zero and s.scaled(0.0).zero
    assert DisturbanceSet("z", np.zeros((3, 2)), -np.ones(2), np.ones(2)).zero  # E = 0: nothing reaches x
    half = s.scaled(0.5)
    c = np.array([1.0, -2.0, 0.5])
    assert np.allclose(half.range(c), 0.5 * np.array(s.range(c)), rtol=1e-12)
    d = s.to_dict()
    assert d["name"] == "gust" and np.array_equal(np.array(d["E"]), s.E) and d["lo"] == s.lo.tolist()
