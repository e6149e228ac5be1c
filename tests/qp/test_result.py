"""What a QP backend returns (doa.qp.result): every field of a solve against a dense KKT solve.

For each backend, QPs with rows ``lo <= G z <= hi``, a box and an equality ``A z = b`` are solved; the
reported active set (``sides``, ``box_sides``) is taken as the working set of a dense KKT system, whose
solution must be ``x``, whose multipliers must have the signs of the reported sides, and whose inactive
constraints must hold.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.core.outcomes import SOLVED
from doa.qp.backend import BACKENDS, make_backend
from doa.qp.result import QPResult, sides_from_multipliers


def kkt(P, c, rows, targets, A, b):
    """Return ``(z, row multipliers, A multipliers)`` of ``min ½z'Pz + c'z, rows z = targets, A z = b``."""
    n = P.shape[0]
    M = np.vstack([rows, A])
    k = M.shape[0]
    K = np.block([[P, M.T], [M, np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.concatenate([-c, targets, b]))
    return sol[:n], sol[n:n + rows.shape[0]], sol[n + rows.shape[0]:]


def problem(rng, n=5, q=7):
    """A strictly convex QP whose unconstrained optimum lies outside its constraints."""
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.3 * np.eye(n)
    return dict(P=P, c=4 * rng.normal(size=n), G=rng.normal(size=(q, n)), lo=-rng.uniform(0.2, 1.0, q),
                hi=rng.uniform(0.2, 1.0, q), box_lo=-rng.uniform(0.3, 1.0, n),
                box_hi=rng.uniform(0.3, 1.0, n),
                A=rng.normal(size=(1, n)), b=0.1 * rng.normal(size=1))


@pytest.mark.parametrize("name", sorted(BACKENDS))
def test_solve_fields_agree_with_the_dense_kkt_solve(name):
    rng = np.random.default_rng(11)
    n_active = 0
    for _ in range(8):
        qp = problem(rng)
        s = make_backend(name, 1e-12)
        s.setup(qp["P"], qp["c"], G=qp["G"], lo=qp["lo"], hi=qp["hi"], box_lo=qp["box_lo"],
                box_hi=qp["box_hi"],
                A=qp["A"], b=qp["b"])
        r = s.solve()
        assert isinstance(r, QPResult) and r._fields == ("x", "status", "sides", "box_sides", "limit")
        assert r.status == SOLVED and r.limit is False
        n = qp["P"].shape[0]
        assert r.x.shape == (n,) and r.sides.shape == (7,) and r.box_sides.shape == (n,)
        assert r.sides.dtype == np.int8 and set(np.unique(r.sides)) <= {-1, 0, 1}
        # the working set the backend reports, as equality rows of a dense KKT system
        rows = np.vstack([qp["G"][r.sides != 0], np.eye(n)[r.box_sides != 0]])
        targets = np.concatenate([np.where(r.sides > 0, qp["hi"], qp["lo"])[r.sides != 0],
                                  np.where(r.box_sides > 0, qp["box_hi"], qp["box_lo"])[r.box_sides != 0]])
        z, lam, _ = kkt(qp["P"], qp["c"], rows, targets, qp["A"], qp["b"])
        tol = 1e-6 if name == "piqp" else 1e-9  # interior point: to its tolerance; active set: exact
        np.testing.assert_allclose(r.x, z, atol=tol)
        # multipliers push outwards at the reported side: >= 0 at an upper bound, <= 0 at a lower one
        side = np.concatenate([r.sides[r.sides != 0], r.box_sides[r.box_sides != 0]])
        assert np.all(side * lam >= -1e-8), (side, lam)
        # and every constraint holds at z, the inactive ones with room
        g = qp["G"] @ z
        assert np.all(g >= qp["lo"] - 1e-9) and np.all(g <= qp["hi"] + 1e-9)
        assert np.all(z >= qp["box_lo"] - 1e-9) and np.all(z <= qp["box_hi"] + 1e-9)
        free = r.sides == 0
        assert np.all((g[free] > qp["lo"][free] + 1e-9) & (g[free] < qp["hi"][free] - 1e-9))
        np.testing.assert_allclose(qp["A"] @ r.x, qp["b"], atol=tol)
        n_active += len(side)
    assert n_active >= 8  # the problems had active constraints to report


def test_sides_from_multipliers_reads_the_active_set_of_a_kkt_point():
    """Multipliers and slacks of a known KKT point give back its active set; the lower side wins a tie."""
    rng = np.random.default_rng(5)
    qp = problem(rng, n=4, q=6)
    # the optimum of the rows-only problem, by the backend, then rebuilt exactly from its active set
    s = make_backend("daqp")
    s.setup(qp["P"], qp["c"], G=qp["G"], lo=qp["lo"], hi=qp["hi"])
    sides = s.solve().sides
    act = sides != 0
    assert act.any()
    target = np.where(sides > 0, qp["hi"], qp["lo"])[act]
    z, lam, _ = kkt(qp["P"], qp["c"], qp["G"][act], target, np.zeros((0, 4)), np.zeros(0))
    z_lo, z_hi = np.zeros(6), np.zeros(6)
    z_hi[np.flatnonzero(act)[lam > 0]] = lam[lam > 0]
    z_lo[np.flatnonzero(act)[lam < 0]] = -lam[lam < 0]
    g = qp["G"] @ z
    got = sides_from_multipliers(z_lo, z_hi, g - qp["lo"], qp["hi"] - g)
    assert got.dtype == np.int8
    np.testing.assert_array_equal(got, sides)
    # hand cases: above slack on each side, neither, and a tie of both sides
    np.testing.assert_array_equal(
        sides_from_multipliers(np.array([0.0, 2.0, 0.1, 3.0]), np.array([2.0, 0.0, 0.1, 3.0]),
                               np.array([1.0, 0.0, 1.0, 0.0]), np.array([0.0, 1.0, 1.0, 0.0])),
        np.array([1, -1, 0, -1], dtype=np.int8))
