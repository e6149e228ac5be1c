"""The condensed MPC of :mod:`doa.controllers.base` against an explicit roll-out of the model and the cost,
and the piqp factory of :mod:`doa.qp.piqp_backend` against its settings."""

from __future__ import annotations

import numpy as np
import piqp

from doa.controllers.base import condensed_cost, prediction
from doa.plant.model import load_plant
from doa.qp.piqp_backend import dense_solver, status_of


def test_prediction_is_the_rolled_out_model():
    rng = np.random.default_rng(3)
    n, p, k, N = 4, 2, 3, 6
    A, B, C = rng.normal(size=(n, n)) / 2, rng.normal(size=(n, p)), rng.normal(size=(k, n))
    x0, Z, w = rng.normal(size=n), rng.normal(size=N * p), rng.normal(size=n)
    H, S, y_w = prediction(A, B, C, N, w)
    x, ys = x0.copy(), []
    for j in range(N):  # x_{j+1} = A x_j + B z_j + w, y_{j+1} = C x_{j+1}
        x = A @ x + B @ Z[j * p:(j + 1) * p] + w
        ys.append(C @ x)
    assert np.allclose(H @ x0 + S @ Z + y_w, np.concatenate(ys), rtol=1e-12, atol=1e-12)


def test_condensed_cost_is_the_summed_stage_cost():
    plant = load_plant("mimo2x5")
    rng = np.random.default_rng(4)
    N, Bin = 4, plant.Bv
    p = Bin.shape[1]
    Q, R = np.eye(plant.k) * 3.0, np.eye(p) * 0.5
    z_star, w = rng.normal(size=p), rng.normal(size=plant.n) * 0.1
    cost = condensed_cost(plant, Bin, Q, R, N, z_star, w)

    def explicit(x0, Z):
        x, J = x0.copy(), 0.0
        for j in range(N):
            z = Z[j * p:(j + 1) * p]
            x = plant.A @ x + Bin @ z + w
            y = plant.C @ x
            J += y @ Q @ y + (z - z_star) @ R @ (z - z_star)
        return J

    x0 = rng.normal(size=plant.n)
    for _ in range(3):  # J(Z) - J(0) = Z'P Z + 2 Z'(Lx x0 + c0): the quadratic the QP minimises
        Z = rng.normal(size=N * p)
        quad = Z @ cost.P @ Z + 2 * Z @ (cost.Lx @ x0 + cost.c0)
        assert np.isclose(explicit(x0, Z) - explicit(x0, np.zeros(N * p)), quad, rtol=1e-10)
    assert np.allclose(cost.P, cost.P.T) and np.linalg.eigvalsh(cost.P).min() > 0


def test_the_piqp_factory_sets_what_it_says():
    s = dense_solver(1e-9, max_iter=7)
    assert (s.settings.eps_abs, s.settings.eps_rel, s.settings.max_iter) == (1e-9, 1e-9 * 1e-2, 7)
    assert not s.settings.verbose
    assert status_of(piqp.PIQP_SOLVED) == "solved"
    assert status_of(piqp.PIQP_MAX_ITER_REACHED) == "solver_failed:PIQP_MAX_ITER_REACHED"
