"""Polytope.support by vertex enumeration against qhull's vertices, HiGHS LPs and the NCR series.

Truth: for d <= 3 the vertices of scipy's HalfspaceIntersection (qhull, independent of the enumeration);
for every d, a HiGHS LP: its point is feasible (so the support is at least its value) and its objective is
optimal to the solver's tolerance (so the support is at most that plus the tolerance).
"""

import glob
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from doa.controllers import allocation
from doa.controllers.allocation import Polytope, build_allocator, enumerate_vertices
from doa.core.errors import DoaError
from doa.loop.ncr import complex_basis, null_controllable_region
from doa.plant.model import Fault, load_plant

REPO = Path(__file__).resolve().parents[2]
PLANT_FILES = sorted(glob.glob(str(REPO / "plants" / "*.toml")) +
                     glob.glob(str(REPO / "tests" / "plants" / "*.toml")))


def _regions():
    """The FCA feasible region (as the FCA-MPC builds it) of every shipped and test plant and fault."""
    out = []
    for f in PLANT_FILES:
        p = load_plant(f)
        for name, fault in p.faults.items():
            try:
                alloc = build_allocator(p.B, fault, p.defaults.W_p, names=p.actuator_names)
            except DoaError:
                continue
            out.append((f"{Path(f).stem}:{name}", alloc.region()))
    return out


REGIONS = _regions()


def _lp(P: Polytope, c: np.ndarray):
    res = linprog(-c, A_ub=P.G, b_ub=P.g, bounds=[(None, None)] * P.dim, method="highs")
    return res


def _check_against_lp(P: Polytope, C: np.ndarray) -> float:
    """Support within the LP's bracket for every row of C; returns the largest |support - c'x_lp| / scale."""
    worst = 0.0
    V = P.vertex_set
    for c in C:
        res = _lp(P, c)
        assert res.status == 0
        h = P.support(c)
        x = res.x
        scale = max(1.0, float(np.abs(c) @ np.abs(x)))
        assert np.all(P.G @ x <= P.g + 1e-9 * (1 + np.abs(P.g)))  # the LP's point is feasible ...
        assert h >= c @ x - 1e-8 * scale  # ... so the support is not below it
        assert h <= c @ x + 1e-6 * scale  # optimal to HiGHS's tolerance
        v = V[np.argmax(V @ c)]
        assert P.contains(v, tol=1e-9 * max(1.0, float(np.abs(P.g).max())))  # the maximiser is inside
        worst = max(worst, abs(h - c @ x) / scale)
    return worst


@pytest.mark.parametrize("label,P", REGIONS, ids=[r[0] for r in REGIONS])
def test_every_plant_region_is_enumerated_and_exact(label, P):
    """Every shipped / test region (d = 1..6) takes the enumeration and agrees with LP and qhull."""
    assert P.vertex_set is not None, label
    rng = np.random.default_rng(0)
    C = np.vstack([np.eye(P.dim), -np.eye(P.dim), rng.standard_normal((12, P.dim))])
    assert _check_against_lp(P, C) < 1e-12
    if P.dim in (2, 3):
        Q = P.vertices()  # qhull
        for c in C:
            assert P.support(c) == pytest.approx(float(np.max(Q @ c)), rel=1e-13, abs=1e-13)


def test_hexagon_by_hand():
    """B = [[1,0,1],[0,1,1]], box [-1,1]^3: the region is the hexagon (±(2,1), ±(1,2), ±(-1,1))."""
    alloc = build_allocator(np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]),
                            Fault("box", -np.ones(3), np.ones(3)))
    P = alloc.region()
    got = {tuple(np.round(v, 12)) for v in P.vertex_set}
    assert got == {(2, 1), (1, 2), (-1, 1), (-2, -1), (-1, -2), (1, -1)}
    assert P.support(np.array([1.0, 1.0])) == 3.0
    assert P.support(np.array([1.0, -1.0])) == 2.0


def _random_slab_polytope(rng, d):
    m = int(rng.integers(d, 13))
    F = rng.standard_normal((m, d))
    u0 = rng.uniform(-0.5, 0.5, m)
    lo, hi = u0 - rng.uniform(0.1, 2.0, m), u0 + rng.uniform(0.1, 2.0, m)
    return Polytope(np.vstack([F, -F]), np.concatenate([hi - u0, u0 - lo]))


@pytest.mark.parametrize("d", [1, 2, 3, 4, 5, 6])
def test_random_slab_polytopes(d):
    """Random allocator-like regions {lo <= F v + u0 <= hi}: vertex set against LP (and qhull, d <= 3)."""
    rng = np.random.default_rng(d)
    worst = 0.0
    for _ in range(8):
        P = _random_slab_polytope(rng, d)
        if np.linalg.matrix_rank(P.G) < d:
            continue
        assert P.vertex_set is not None
        C = rng.standard_normal((8, d)) * 10.0 ** rng.uniform(-3, 3, (8, 1))
        worst = max(worst, _check_against_lp(P, C))
        if d in (2, 3):
            Q = P.vertices()
            for c in C:
                ref = float(np.max(Q @ c))
                assert P.support(c) == pytest.approx(ref, rel=1e-11, abs=1e-11 * np.abs(c).sum())
    assert worst < 1e-9


@pytest.mark.parametrize("d", [1, 2, 3, 4])
def test_random_general_polytopes_and_unbounded_ones(d):
    """Rows without an opposite (one-sided), bounded or not: the enumeration only where an LP agrees."""
    rng = np.random.default_rng(10 + d)
    seen = {"bounded": 0, "unbounded": 0}
    for _ in range(16):
        p = int(rng.integers(d + 1, 3 * d + 3))
        G = rng.standard_normal((p, d))
        P = Polytope(G, rng.uniform(0.1, 1.0, p))
        dirs = np.vstack([np.eye(d), -np.eye(d), rng.standard_normal((2, d))])
        status = [_lp(P, c).status for c in dirs]
        # bounded iff every coordinate direction is (the random ones only add unbounded cases' witnesses)
        if all(s == 0 for s in status[:2 * d]):
            seen["bounded"] += 1
            assert P.vertex_set is not None
            _check_against_lp(P, rng.standard_normal((4, d)))
        else:  # unbounded: never enumerated, the LP reports it as before
            seen["unbounded"] += 1
            assert P.vertex_set is None
            bad = dirs[next(i for i, s in enumerate(status) if s != 0)]
            with pytest.raises(DoaError, match="support LP failed"):
                P.support(bad)
    assert seen["bounded"] >= 1 and seen["unbounded"] >= 1, seen  # both branches exercised


def test_empty_and_degenerate_polytopes_fall_back_to_the_lp():
    """Empty (lo > hi), rank-deficient (a slab containing a line) and flat (lo = hi) polytopes."""
    G = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    empty = Polytope(G, np.array([1.0, 1.0, -2.0, 1.0]))  # 2 <= x <= 1
    assert empty.vertex_set is None
    with pytest.raises(DoaError, match="support LP failed"):
        empty.support(np.array([1.0, 0.0]))
    line = Polytope(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([1.0, 1.0]))  # |x| <= 1, y free
    assert line.vertex_set is None
    with pytest.raises(DoaError, match="support LP failed"):
        line.support(np.array([0.0, 1.0]))
    half = Polytope(G, np.array([1.0, np.inf, 1.0, 1.0]))  # an infinite bound: to linprog, as before
    assert half.vertex_set is None
    with pytest.raises(ValueError, match="b_ub must not contain values inf"):
        half.support(np.array([0.0, 1.0]))
    flat = Polytope(G, np.array([1.0, 0.0, 1.0, 0.0]))  # the segment y = 0, |x| <= 1
    assert flat.vertex_set is not None
    assert flat.support(np.array([2.0, 5.0])) == 2.0
    assert flat.support(np.array([-1.0, 3.0])) == 1.0


def test_limits_send_the_polytope_to_the_lp(monkeypatch):
    """Above MAX_CANDIDATES, or with a basis between SINGULAR_RCOND and WELL_RCOND: the LP decides."""
    P = _random_slab_polytope(np.random.default_rng(3), 3)
    assert enumerate_vertices(P.G, P.g) is not None
    monkeypatch.setattr(allocation, "MAX_CANDIDATES", 8)
    assert enumerate_vertices(P.G, P.g) is None
    Q = Polytope(P.G, P.g)
    c = np.array([1.0, 2.0, -0.5])
    assert Q.vertex_set is None and Q.support(c) == pytest.approx(-_lp(Q, c).fun, rel=1e-9)
    monkeypatch.undo()
    eps = 1e-8  # two nearly parallel rows: s_min / s_max ~ 5e-9
    G = np.array([[1.0, 0.0], [1.0, eps], [0.0, 1.0]])
    assert enumerate_vertices(np.vstack([G, -G]), np.ones(6)) is None


def test_region_support_needs_no_scipy_optimize():
    """An FCA-MPC's v_range (the NCR's input set) runs without importing scipy.optimize."""
    code = ("import sys, numpy as np\n"
            "from doa.plant.model import load_plant\n"
            "from doa.controllers.mpc import FCAMPC\n"
            "p = load_plant('mimo2x5')\n"
            "print(FCAMPC(p, p.fault('stuck')).v_range(np.array([1.0, -2.0])))\n"
            "print('scipy.optimize' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip().splitlines()[-1] == "False"


_FIRST_RAY = """
import json, os, sys
import doa.estimator.worker as worker
search = worker.search_ray
def first(*args, **kwargs):
    search(*args, **kwargs)
    print(json.dumps([m for m in ("scipy.optimize", "scipy.spatial") if m in sys.modules]), flush=True)
    os._exit(0)
worker.search_ray = first
from doa.cli.app import main
sys.argv = ["doa", "estimate", "--plant", "mimo2x5", "--fault", "stuck", "--controller", "fca", "--rays",
            "grid:2", "--jobs", "1", "--quiet", "--out", sys.argv[1]]
main()
"""


def test_first_ray_of_an_fca_estimate_needs_no_scipy_optimize(tmp_path):
    """The fresh process's first FCA-MPC ray (its NCR bound: region supports) imports no LP solver."""
    proc = subprocess.run([sys.executable, "-c", _FIRST_RAY, str(tmp_path / "r.parquet")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("plant,fault", [("spiral", "none"), ("spiral", "stuck"), ("mixed", "none")])
def test_complex_pair_ncr_matches_its_series(plant, fault):
    """Complex anti-stable pair: the NCR's support rows lie above the exact series, and within 1e-4 of it.

    Truth: ``h(y) = sum_k max_j v_j' (-M' L^-(k+1)' y)`` over qhull's vertices ``v_j`` of the region, summed
    until the terms underflow.  (With HiGHS's objective values, ~1e-7 off, the outer polygon of ``M V`` was
    up to 40 % too large.)
    """
    from doa.controllers.mpc import FCAMPC

    p = load_plant(str(REPO / "tests" / "plants" / f"{plant}.toml"))
    ctl = FCAMPC(p, p.fault(fault))
    ncr = null_controllable_region(p.A, p.Bv, ctl.v_range)
    W_dense, _, hi_dense = ncr.radius_rows
    lam, vecs = np.linalg.eig(p.A.T)
    i = next(k for k in range(len(lam)) if abs(lam[k]) > 1 + 1e-9 and lam[k].imag >= 1e-12)
    W, L = complex_basis(lam[i], vecs[:, i])
    M = W @ p.Bv
    V = ctl.region.vertices()
    pairs = hi_dense.size
    ang = np.pi * np.arange(2 * pairs) / pairs
    Yk = np.linalg.inv(L).T @ np.vstack([np.cos(ang), np.sin(ang)])
    h = np.zeros(2 * pairs)
    while np.abs(Yk).max() > 1e-300:
        h += (V @ (M.T @ -Yk)).max(axis=0)
        Yk = np.linalg.inv(L).T @ Yk
    true_hi = h[:pairs]
    rows = np.vstack([np.cos(ang[:pairs]), np.sin(ang[:pairs])]).T @ W
    np.testing.assert_allclose(W_dense, rows, atol=1e-12)
    assert np.all(hi_dense >= true_hi * (1 - 1e-12))
    assert np.all(hi_dense <= true_hi * (1 + 1e-4))
