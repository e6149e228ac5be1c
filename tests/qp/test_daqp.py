"""DAQP as the hot-started backend of the cache's miss path: exact against a dense KKT solve and piqp."""

from __future__ import annotations

import numpy as np
import pytest

from doa.bench.qp_replay import record_qps
from doa.controllers.base import CondensedMPC
from doa.loop.closedloop import ClosedLoop
from doa.qp.backend import make_backend
from doa.qp.daqp_backend import DaqpBackend

from .test_fastqp import _kkt_reference


@pytest.fixture(scope="module")
def recorded(mimo):
    """QPs of mimo2x5 stuck in bisection order (two rays, tol 1e-2), per controller."""
    return {c: record_qps(mimo, "stuck", c, "sphere:2", tol=1e-2) for c in ("fca", "standard")}


def _copy(qp, **kw):
    return CondensedMPC(qp.P, qp.Lx, qp.c0, qp.G, qp.lo, qp.hi, Lw=qp.Lw, **kw)


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_daqp_hot_started_alone_is_the_kkt_optimum(mimo, recorded, controller):
    """DAQP, hot-started from its previous solve, against the dense KKT solve of its set and piqp at eps
    1e-12."""
    qp = ClosedLoop(mimo, "stuck", controller).ctl.qp
    X = recorded[controller][::5]
    d, p = make_backend("daqp"), make_backend("piqp", 1e-12)
    for s in (d, p):
        if qp.G is None:
            s.setup(qp.P, qp.c0, box_lo=qp.lo, box_hi=qp.hi)
        else:
            s.setup(qp.P, qp.c0, G=qp.G, lo=qp.lo, hi=qp.hi)
    worst_d = worst_p = 0.0
    for x in X:
        c = qp.Lx @ x + qp.c0
        d.update(c=c)
        p.update(c=c)
        rd, rp = d.solve(), p.solve()
        assert rd.status == rp.status == "solved"
        ref = _kkt_reference(qp, c, rd.x)  # also checks primal and dual feasibility of DAQP's set
        worst_d = max(worst_d, float(np.abs(rd.x - ref).max()))
        worst_p = max(worst_p, float(np.abs(rp.x - ref).max()))
    assert worst_d < 1e-10
    assert worst_p < 1e-3  # piqp "solved" at eps 1e-12 is off by up to ~1e-4 on some of these QPs


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_miss_path_by_daqp_equals_miss_path_by_piqp(mimo, recorded, controller):
    """The same recorded QPs through the cache with DAQP or piqp on a miss: the same exact optimum."""
    qp = ClosedLoop(mimo, "stuck", controller).ctl.qp
    a, b = _copy(qp, miss="daqp"), _copy(qp, miss=None)
    for x in recorded[controller]:
        za, sa = a.solve(x)
        zb, sb = b.solve(x)
        assert sa == sb == "solved"
        np.testing.assert_allclose(za, zb, atol=1e-10, rtol=0)
    assert a.solved_by["daqp"] > 0 and set(b.solved_by) == {"piqp"}
    assert a.solved_by["daqp"] >= 0.9 * sum(a.solved_by.values())  # DAQP answers (nearly) every miss


def test_a_failing_daqp_falls_back_to_piqp(mimo, recorded):
    """DAQP stopped after one iteration: piqp answers those misses, and the optimum is still exact."""
    qp = ClosedLoop(mimo, "stuck", "fca").ctl.qp
    a = _copy(qp, miss="daqp")
    a.hot = DaqpBackend(max_iter=1)
    a.hot.setup(qp.P, qp.c0, G=qp.G, lo=qp.lo, hi=qp.hi)
    for x in recorded["fca"][:300]:
        z, st = a.solve(x)
        assert st == "solved"
        np.testing.assert_allclose(z, _kkt_reference(qp, qp.Lx @ x + qp.c0, z), atol=1e-10, rtol=0)
    assert a.solved_by["piqp"] > 0
