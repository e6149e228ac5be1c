"""The fused loop (one mat-vec per step) against a plain step-by-step loop of plant step and controller.

The reference below is written out here, from :class:`doa.plant.step.PlantStep` and ``controller.step``
alone: NCR exit, then the terminal certificate (with the same back-off after a failed roll-out), then one
QP solve, the clip into the pinned box and ``x+ = A x + G u + a``.  The fused loop must give the same
outcome at the same step, and (run with a budget of ``t`` steps) the same state after ``t`` steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.core.outcomes import CONVERGED, DIVERGED, SOLVED, UNDECIDED
from doa.loop.closedloop import ClosedLoop
from doa.loop.fastloop import FusedLoop, Rollout
from doa.plant.model import load_plant
from doa.plant.step import PlantStep

CASES = [("mimo2x5", "stuck", "fca"), ("mimo2x5", "stuck", "standard"), ("mimo2x5", "weak2", "fca"),
         ("mimo2x5", "weak2", "standard"), ("mimo2x5", "tighter", "fca")]


def plain_loop(ps, ctl, ncr, cert, x0, budget):
    """Return ``(outcome, steps, states)`` of the closed loop run one QP solve per step."""
    x = np.array(x0, dtype=float)
    states = [x]
    next_try, wait = 0, 1
    for t in range(budget):
        if ncr.left(x):
            return DIVERGED, t, states
        if t >= next_try and cert.in_free(x):
            if cert.certifies(x)[0]:
                return CONVERGED, t, states
            next_try, wait = t + wait, wait * 2
        mv = ctl.step(x)
        if mv.status != SOLVED:
            return mv.status, t + 1, states
        x = ps.next(x, ps.clip(mv.u))
        states.append(x)
    return (DIVERGED if ncr.left(x) else UNDECIDED), budget, states


def _starts(loop, n, count=3, seed=0):
    """States along random directions at 0.3, 0.8 and 1.1 of the NCR radius (in, either side, out)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        d = rng.standard_normal(n)
        d /= np.linalg.norm(d)
        R = loop.ncr_final.radius(d)
        R = R if np.isfinite(R) else 10.0
        out += [s * R * d for s in (0.3, 0.8, 1.1)]
    return out


@pytest.mark.parametrize("plant,fault,controller", CASES)
def test_fused_loop_equals_the_plain_loop(plant, fault, controller):
    p = load_plant(plant)
    loop = ClosedLoop(p, fault, controller)
    ps = PlantStep.of(p, p.fault(fault))
    fused = FusedLoop(ps, loop.ctl, loop.ncr_final, loop.cert)
    outcomes = set()
    for x0 in _starts(loop, p.n):
        ref, steps, states = plain_loop(ps, loop.ctl, loop.ncr_final, loop.cert, x0, 400)
        assert fused.run(x0, 400) == (ref, steps)
        outcomes.add(ref)
        # the trajectory: stopped after t < steps steps the fused loop is undecided at the plain loop's state
        for t in range(1, min(steps, 80)):
            out, taken = fused.run(x0, t)
            assert (out, taken) == (UNDECIDED, t)
            scale = max(1.0, float(np.abs(states[t]).max()))
            np.testing.assert_allclose(fused.x_end, states[t], rtol=0, atol=1e-12 * scale)
    assert {CONVERGED, DIVERGED} <= outcomes  # both early exits were exercised


def test_closed_loop_run_uses_the_fused_loop_and_agrees_with_run_steps():
    p = load_plant("mimo2x5")
    loop = ClosedLoop(p, "stuck", "fca")
    assert isinstance(loop.fused, FusedLoop)
    for x0 in _starts(loop, p.n, seed=1):
        assert loop.run(x0) == loop.run_steps(x0)


def _near_free_boundary(cert, d, rng):
    """A state along ``d`` at 90-100 % of the way to the boundary of ``X_free``."""
    g = cert.Gx @ d
    with np.errstate(divide="ignore"):
        reach = np.where(g > 0, cert.hi / g, np.where(g < 0, cert.lo / g, np.inf))
    return d * float(reach.min()) * rng.uniform(0.9, 1.0)


@pytest.mark.parametrize("plant,chunk", [("thrusters3", 8), ("mimo2x5", 5)])
def test_rollout_certifies_as_the_terminal_certificate(plant, chunk):
    """Chunked roll-out powers give the certificate's verdict, on states near the edge of ``X_free``."""
    p = load_plant(plant)
    cert = ClosedLoop(p, "stuck", "fca").cert
    ro = Rollout(cert, chunk=chunk)
    rng = np.random.default_rng(2)
    verdicts, longest = [], 0
    for _ in range(300):
        x = _near_free_boundary(cert, rng.standard_normal(p.n), rng)
        if not cert.in_free(x):
            continue
        want, steps = cert.certifies(x)
        assert ro.certifies(x) == want
        verdicts.append(want)
        longest = max(longest, steps)
    assert True in verdicts and False in verdicts
    assert longest > 2 * chunk  # roll-outs spanning several chunks were compared
