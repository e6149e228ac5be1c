"""Parallel constraint rows merged exactly: the same feasible set, the same optimum, other rows untouched."""

from __future__ import annotations

import numpy as np

from doa.controllers.base import CondensedMPC
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant
from doa.qp.rows import merge_parallel_rows

from ..conftest import REPO
from .test_backend import kkt_enumeration
from .test_fastqp import _kkt_reference


def test_merged_rows_keep_the_feasible_set_and_the_optimum():
    """Random rows with scaled and negated copies: the intersection of the bounds, the same optimum."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        base = rng.normal(size=(3, 3))
        alpha = np.array([1.0, 2.5, -0.5, 1.0])
        G = np.vstack([base, alpha[1] * base[0], alpha[2] * base[1], alpha[3] * base[2]])
        lo, hi = -rng.uniform(0.2, 1.5, 6), rng.uniform(0.2, 1.5, 6)
        G2, lo2, hi2, keep = merge_parallel_rows(G, lo, hi)
        assert keep.tolist() == [0, 1, 2]
        np.testing.assert_array_equal(G2, base)  # the first row of each group, bit for bit
        for _ in range(5):  # a point is feasible for the merged rows iff for the original ones
            z = rng.normal(size=3)
            assert np.all((G @ z >= lo) & (G @ z <= hi)) == np.all((G2 @ z >= lo2) & (G2 @ z <= hi2))
        if np.all(lo2 < hi2):
            M = rng.normal(size=(3, 3))
            P, c = M @ M.T + np.eye(3), 3 * rng.normal(size=3)
            z1, _ = kkt_enumeration(P, c, G2, lo2, hi2)
            g = G @ z1
            assert np.all(g >= lo - 1e-9) and np.all(g <= hi + 1e-9)  # the merged optimum is feasible for G
    G = rng.normal(size=(5, 3))
    lo, hi = -np.ones(5), np.ones(5)
    out = merge_parallel_rows(G, lo, hi)
    assert out[0] is G and out[1] is lo and out[2] is hi  # nothing parallel: the inputs themselves


def test_identical_actuators_give_the_same_fca_moves_with_usable_active_sets():
    """box6 (two identical actuators per mode): merged rows give the moves of the unmerged QP, from the
    cache."""
    plant = load_plant(REPO / "tests" / "plants" / "box6.toml")
    loop = ClosedLoop(plant, "stuck", "fca")
    ctl = loop.ctl
    qp = ctl.qp
    h = ctl.alloc.healthy
    G = np.kron(np.eye(ctl.N), ctl.alloc.F[h])
    lo = np.tile(ctl.alloc.lo[h] - ctl.alloc.u0[h], ctl.N)
    hi = np.tile(ctl.alloc.hi[h] - ctl.alloc.u0[h], ctl.N)
    assert qp.G.shape[0] == 30 and G.shape[0] == 55  # 11 healthy actuator rows per step, 6 directions
    raw = CondensedMPC(qp.P, qp.Lx, qp.c0, G, lo, hi, miss=None)
    x = 12.0 * np.array([1.0, -1.0, 0.8, -0.6, 0.5, -0.4])
    for _ in range(40):
        z, st = qp.solve(x)
        zr, sr = raw.solve(x)
        assert st == sr == "solved"
        np.testing.assert_allclose(z, _kkt_reference(qp, qp.Lx @ x + qp.c0, z), atol=1e-10, rtol=0)
        g = G @ z
        assert np.all(g >= lo - 1e-9) and np.all(g <= hi + 1e-9)  # feasible for the unmerged rows
        np.testing.assert_allclose(z, zr, atol=1e-4, rtol=0)  # raw: piqp's answer (its own accuracy)
        x = loop.plant_step.next(x, loop.plant_step.clip(ctl.E @ z + ctl.e0))
    merged = sum(qp.solved_by.values())
    # the unmerged QP falls to piqp on many steps (16 of 40 here), the merged one is answered by the cache
    assert raw.solved_by["piqp"] >= 10 and merged <= 5 and raw.solved_by["piqp"] > 2 * merged
