"""The QP backend interface: results against an exact enumeration of active sets; piqp stays in its module."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from doa.core.errors import DoaError
from doa.core.outcomes import SOLVED
from doa.qp.backend import BACKENDS, make_backend

from ..conftest import REPO

# piqp's API: the module, its classes and status codes, the result object and its multiplier/slack fields
PIQP_NAMES = re.compile(r"^\s*(import|from) piqp\b|\bpiqp\.\w|PIQP_|DenseSolver|SparseSolver|"
                        r"\.(z_l|z_u|s_l|s_u|z_bl|z_bu|s_bl|s_bu)\b|\.result\.(x|y|z\w*|s\w*|info)\b", re.M)


def test_no_piqp_name_outside_its_backend():
    """The calls, status codes and multiplier fields of piqp appear only in ``doa/qp/piqp_backend.py``."""
    bad = []
    for path in sorted((REPO / "doa").rglob("*.py")):
        if path.relative_to(REPO).as_posix() == "doa/qp/piqp_backend.py":
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if PIQP_NAMES.search(line):
                bad.append(f"{path.relative_to(REPO)}:{i}: {line.strip()}")
    assert not bad, "\n".join(bad)
    for line in ("st == piqp.PIQP_SOLVED", "e = learn(r.z_l)", "import piqp", "s.result.x.copy()"):
        assert PIQP_NAMES.search(line), line  # the pattern bites


def kkt_enumeration(P, c, G, lo, hi):
    """Return the optimum of ``min ½z'Pz + c'z, lo <= Gz <= hi`` and its sides by trying every active set."""
    q, n = G.shape
    for k in range(0, n + 1):
        for rows in itertools.combinations(range(q), k):
            for sgn in itertools.product((-1, 1), repeat=k):
                r = list(rows)
                b = np.where(np.array(sgn) > 0, hi[r], lo[r]) if k else np.zeros(0)
                Ga = G[r]
                K = np.block([[P, Ga.T], [Ga, np.zeros((k, k))]])
                sol = np.linalg.solve(K, np.concatenate([-c, b]))
                z, lam = sol[:n], sol[n:]
                g = G @ z
                if np.all(g >= lo - 1e-9) and np.all(g <= hi + 1e-9) and np.all(np.array(sgn) * lam >= -1e-9):
                    sides = np.zeros(q, dtype=np.int8)
                    sides[r] = sgn
                    return z, sides
    raise AssertionError("no KKT point")


@pytest.mark.parametrize("name", sorted(BACKENDS))
def test_backend_solves_exactly_with_the_active_set(name):
    """Random strictly convex QPs: ``x`` and ``sides`` are the enumerated KKT point's; after updates too."""
    rng = np.random.default_rng(3)
    n, q = 4, 6
    for _ in range(6):
        M = rng.normal(size=(n, n))
        P = M @ M.T + 0.5 * np.eye(n)
        G = rng.normal(size=(q, n))
        lo, hi = -rng.uniform(0.2, 1.0, q), rng.uniform(0.2, 1.0, q)
        s = make_backend(name, 1e-12)
        c = 3 * rng.normal(size=n)
        s.setup(P, c, G=G, lo=lo, hi=hi)
        for _ in range(3):
            r = s.solve()
            z, sides = kkt_enumeration(P, c, G, lo, hi)
            assert r.status == SOLVED and not r.limit
            np.testing.assert_allclose(r.x, z, atol=1e-6)  # an interior-point backend: to its tolerance
            np.testing.assert_array_equal(r.sides, sides)
            c = 3 * rng.normal(size=n)
            s.update(c=c)
        # the box form reports box sides
        b = make_backend(name, 1e-12)
        b.setup(P, c, box_lo=lo[:n], box_hi=hi[:n])
        r = b.solve()
        z, sides = kkt_enumeration(P, c, np.eye(n), lo[:n], hi[:n])
        np.testing.assert_allclose(r.x, z, atol=1e-6)
        np.testing.assert_array_equal(r.box_sides, sides)


def test_iteration_limit_is_reported_not_failed():
    """A budget of one iteration stops early: ``limit`` set, status not solved, an iterate returned."""
    rng = np.random.default_rng(0)
    M = rng.normal(size=(6, 6))
    s = make_backend("piqp", 1e-12, max_iter=1)
    s.setup(M @ M.T + np.eye(6), rng.normal(size=6), G=rng.normal(size=(8, 6)), lo=-0.1 * np.ones(8),
            hi=0.1 * np.ones(8))
    r = s.solve()
    assert r.limit and r.status != SOLVED and r.x.shape == (6,) and r.sides is None


def test_unknown_backend_lists_the_valid_ones():
    """An unknown backend name is one error naming the valid ones."""
    with pytest.raises(DoaError, match="QP backend.*piqp"):
        make_backend("cplex")
