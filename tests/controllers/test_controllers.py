"""FCA-MPC and standard MPC against theory (LQ equivalence) and an independent solver (scipy)."""

import numpy as np
import pytest
from scipy.optimize import minimize

from doa.controllers import make_controller
from doa.controllers.allocation import pseudo_inverse
from doa.core.errors import DoaError, FaultError
from doa.plant.model import Fault
from doa.simulation.runs import SimulationSpec, simulate


def small_state(mimo, scale=1e-2):
    return np.linalg.pinv(mimo.C) @ np.array([scale, -scale])


def test_lq_equivalence_unconstrained(mimo):
    """Standard MPC with R_u equals FCA-MPC with R_v = (B R_u^-1 B')^-1 and the R_u-weighted
    pseudo-inverse."""
    Ru = np.diag([1.0, 2.0, 0.5, 3.0, 1.5])
    Rv = np.linalg.inv(mimo.B @ np.linalg.solve(Ru, mimo.B.T))
    fault = mimo.fault("none")
    std = make_controller("standard", mimo, fault, R=Ru)
    fca = make_controller("fca", mimo, fault, R=Rv, W_p=Ru)
    np.testing.assert_allclose(fca.Ku, std.Ku, atol=1e-10 * np.abs(std.Ku).max())
    x = small_state(mimo)
    np.testing.assert_allclose(fca.step(x).u, std.step(x).u, atol=1e-8)


@pytest.mark.parametrize("W_p", ["R_u", "plant"])
@pytest.mark.parametrize("fault", ["none", "stuck"])
def test_lq_equivalence_closed_loop(mimo, W_p, fault):
    """LQ equivalence (docs/theory.md §2): FCA-MPC with R_v = (B_sa R_u^-1 B_sa')^-1 has standard MPC's law.

    Whatever the allocator's weight W_p (the R_u-weighted pseudo-inverse or the plant's identity), B F = I,
    so both controllers produce the same v = B u: the same closed loop A_cl (to 1e-9), and from a small x0
    where no constraint is active the same trajectory of v.  With a stuck actuator the same holds on the
    healthy actuators: standard MPC's target u* makes u - u* the deviation that produces v.
    """
    Ru = np.diag([1.0, 2.0, 0.5, 3.0, 1.5])
    cond = mimo.fault(fault)
    h = cond.healthy
    Bsa = mimo.B[:, h]
    Rv = np.linalg.inv(Bsa @ np.linalg.solve(Ru[np.ix_(h, h)], Bsa.T))
    std = make_controller("standard", mimo, cond, R=Ru)
    fca = make_controller("fca", mimo, cond, R=Rv, **({"W_p": Ru} if W_p == "R_u" else {}))
    np.testing.assert_allclose(fca.A_cl, std.A_cl, rtol=0, atol=1e-9)
    assert np.abs(std.A_cl - mimo.A).max() > 1e-3  # the law does act
    x0 = small_state(mimo, 1.0)
    lo, hi = cond.pinned()
    B = mimo.B
    traj = {}
    for name, ctl in (("fca", fca), ("standard", std)):
        Gx, glo, ghi = ctl.free_region()
        assert np.all((Gx @ x0 > glo) & (Gx @ x0 < ghi))  # no constraint active along the whole plan
        x, vs = x0.copy(), []
        for _ in range(200):
            u = ctl.step(x).u
            assert np.all(u[h] > lo[h]) and np.all(u[h] < hi[h])  # no healthy actuator at a limit
            vs.append(B @ u)
            x = mimo.A @ x + mimo.Bv @ (B @ u)
        traj[name] = np.array(vs)
    scale = np.abs(traj["standard"]).max()
    np.testing.assert_allclose(traj["fca"], traj["standard"], rtol=0, atol=1e-9 * scale)


def _qp_scipy(ctl, x):
    """The condensed QP of ``ctl`` at ``x`` solved by scipy's SLSQP (an independent solver)."""
    qp = ctl.qp
    c = qp.Lx @ x + qp.c0
    G, lo, hi = qp.constraint_rows()
    cons = [{"type": "ineq", "fun": lambda z: hi - G @ z, "jac": lambda z: -G},
            {"type": "ineq", "fun": lambda z: G @ z - lo, "jac": lambda z: G}]
    res = minimize(lambda z: 0.5 * z @ qp.P @ z + c @ z, np.zeros(qp.P.shape[0]), jac=lambda z: qp.P @ z + c,
                   constraints=cons, method="SLSQP", options={"ftol": 1e-13, "maxiter": 2000})
    # status 8 ("positive directional derivative") is SLSQP reaching its precision limit at the optimum
    assert res.success or res.status == 8, res.message
    # polish: solve the KKT system of the active set SLSQP identified, then check optimality exactly
    gz = G @ res.x
    up, dn = gz > hi - 1e-6, gz < lo + 1e-6
    GA = np.vstack([G[up], G[dn]])
    bA = np.concatenate([hi[up], lo[dn]])
    nA, nz = GA.shape[0], qp.P.shape[0]
    K = np.block([[qp.P, GA.T], [GA, np.zeros((nA, nA))]])
    sol = np.linalg.solve(K, np.concatenate([-c, bA]))
    z, lam = sol[:nz], sol[nz:]
    assert np.all(G @ z <= hi + 1e-9) and np.all(G @ z >= lo - 1e-9)  # primal feasible
    assert np.all(lam[: up.sum()] >= -1e-9) and np.all(lam[up.sum():] <= 1e-9)  # dual feasible
    return z


@pytest.mark.parametrize("controller", ["fca", "standard"])
@pytest.mark.parametrize("fault", ["none", "stuck"])
def test_constrained_qp_matches_scipy(mimo, controller, fault):
    ctl = make_controller(controller, mimo, mimo.fault(fault))
    x = np.linalg.pinv(mimo.C) @ np.array([40.0, 60.0])  # far enough that constraints are active
    z, status = ctl.qp.solve(x)
    assert status == "solved"
    G, lo, hi = ctl.qp.constraint_rows()
    active = np.sum((G @ z > hi - 1e-6) | (G @ z < lo + 1e-6))
    assert active > 0, "the test state must make some constraint active"
    np.testing.assert_allclose(z, _qp_scipy(ctl, x), atol=1e-6)


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_stuck_actuator_regulates_to_origin_without_offset(mimo, controller):
    rec = simulate(SimulationSpec(mimo, controller, "stuck", small_state(mimo, 0.3), 400))
    assert rec.attrs["final_status"] == "solved"
    assert np.linalg.norm(rec.attrs["x_final"]) < 1e-6
    assert np.all(rec.u_1 == 0.5)


def test_naive_standard_mpc_has_an_offset(mimo):
    rec = simulate(SimulationSpec(mimo, "standard", "stuck", small_state(mimo, 0.3), 400,
                                  params={"target": "zero"}))
    assert np.linalg.norm(rec.attrs["x_final"]) > 1e-3
    y_end = rec[["y_0", "y_1"]].iloc[-1].to_numpy()
    assert np.abs(y_end).max() > 1e-3  # the offset shows in the outputs


def test_standard_target_is_the_min_norm_steady_input(mimo):
    std = make_controller("standard", mimo, mimo.fault("stuck"))
    Bsa = np.delete(mimo.B, 1, axis=1)
    np.testing.assert_allclose(Bsa @ std.u_star + mimo.B[:, 1] * 0.5, 0, atol=1e-14)
    np.testing.assert_allclose(std.u_star, -pseudo_inverse(Bsa) @ (mimo.B[:, 1] * 0.5))


def test_standard_target_not_admissible_is_an_error():
    from doa.plant.model import load_plant

    mimo = load_plant("mimo2x5")
    f = Fault("tight-stuck", -0.05 * np.ones(5), 0.05 * np.ones(5), stuck=((1, 1.0),))
    with pytest.raises(FaultError, match="origin is not reachable for standard MPC"):
        make_controller("standard", mimo, f)


def test_unknown_controller_lists_the_valid_ones(mimo):
    with pytest.raises(DoaError, match="unknown controller 'lqr'; valid: .*fca.*standard"):
        make_controller("lqr", mimo, mimo.fault("none"))


def test_fca_never_asks_for_an_infeasible_allocation(mimo):
    """Along a saturating trajectory the allocated commands stay inside the box (no clipping needed)."""
    rec = simulate(SimulationSpec(mimo, "fca", "tighter", np.linalg.pinv(mimo.C) @ np.array([20.0, 15.0]),
                                  150))
    ucmd = rec[[f"ucmd_{i}" for i in range(5)]].to_numpy()
    assert np.abs(ucmd).max() <= 0.5 + 1e-7
    assert np.abs(ucmd).max() > 0.5 - 1e-6  # the limits were reached
    vd = rec[["vd_0", "vd_1"]].to_numpy()
    v = rec[["v_0", "v_1"]].to_numpy()
    np.testing.assert_allclose(v, vd, atol=1e-6)


def test_one_piqp_factory_one_outcome_module_one_error_module():
    """The piqp settings, the outcome constants and the error classes are each defined in one module."""
    import re

    from ..conftest import REPO

    for path in (REPO / "doa").rglob("*.py"):
        text = path.read_text()
        if path.name != "piqp_backend.py":
            assert "piqp.DenseSolver(" not in text and ".eps_abs =" not in text, path
        if path.name != "outcomes.py":
            names = r"SOLVED|CONVERGED|DIVERGED|UNDECIDED|OK|CAPPED|NOT_STAR|RAY_STATUSES"
            assert not re.search(rf"^({names})\b[\w, ]*=", text, re.M), path
        if path.name != "errors.py":
            assert not re.search(r"^class \w+Error\(", text, re.M), path
