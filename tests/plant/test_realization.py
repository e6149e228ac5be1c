"""The transfer-matrix realization of mimo2x5 against the impulse response of G(z) (eq. 34)."""

import numpy as np
import pytest

from doa.plant.realization import transfer_matrix_ss, zoh

GAIN = np.array([[0.74, -0.88], [0.58, -1.4]])
POLE = np.array([[0.94, 0.95], [0.91, 1.07]])
DELAY = np.array([[1, 3], [7, 1]])


def impulse_G(t: int) -> np.ndarray:
    """h[t] of G_ij = b z^-k / (z - a) = b z^-(k+1) / (1 - a z^-1): b a^(t-k-1) for t >= k+1."""
    h = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            if t >= DELAY[i, j] + 1:
                h[i, j] = GAIN[i, j] * POLE[i, j] ** (t - DELAY[i, j] - 1)
    return h


def test_markov_parameters_equal_impulse_response(mimo):
    Ak = np.eye(mimo.n)
    for t in range(1, 41):
        markov = mimo.C @ Ak @ mimo.Bv
        np.testing.assert_allclose(markov, impulse_G(t), rtol=0, atol=1e-12)
        Ak = Ak @ mimo.A


def test_state_order_and_names(mimo):
    assert mimo.state_names == ("y11", "y12", "y21", "y22",
                                *[f"v1[t-{s}]" for s in range(1, 8)], *[f"v2[t-{s}]" for s in range(1, 4)])
    assert mimo.A.shape == (14, 14) and mimo.Bv.shape == (14, 2) and mimo.C.shape == (2, 14)


def test_realization_is_minimal(mimo):
    """PBH test: rank [A - λI, B] = n and rank [A - λI; C] = n at every eigenvalue."""
    n = mimo.n
    for lam in np.linalg.eigvals(mimo.A):
        M = mimo.A - lam * np.eye(n)
        assert np.linalg.matrix_rank(np.hstack([M, mimo.Bv]), tol=1e-9) == n
        assert np.linalg.matrix_rank(np.vstack([M, mimo.C]), tol=1e-9) == n


def test_zero_delay_element_enters_directly():
    ss = transfer_matrix_ss([[2.0]], [[0.5]], [[0]])
    assert ss.state_names == ("y11",)
    np.testing.assert_allclose(ss.B, [[2.0]])


def test_zoh_of_integrator_is_exact():
    Ad, Bd = zoh(np.array([[0.0]]), np.array([[1.0]]), 0.1)
    np.testing.assert_allclose(Ad, [[1.0]])
    np.testing.assert_allclose(Bd, [[0.1]], rtol=1e-12)


def test_admire_discretisation_matches_expm():
    from scipy.linalg import expm

    from doa.plant.model import load_plant

    p = load_plant("admire")
    Ac = np.array([[-0.543, 0.013, 0, 0.978, 0], [0, -0.12, 0.221, 0, -0.966], [0, -10.52, -0.997, 0, 0.617],
                   [2.62, -0.003, 0, -0.506, 0], [0, 0.708, -0.093, 0, -0.213]])
    np.testing.assert_allclose(p.A, expm(Ac * p.Ts), atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(p.limits.lo), [-55, -30, -30, -30])
    np.testing.assert_allclose(np.rad2deg(p.limits.rate), [50, 150, 150, 100])


@pytest.mark.parametrize("pos", [(0.0, 0.0), (0.2, -0.1)])
def test_cable_effectiveness_columns_are_unit_vectors_towards_motors(pos):
    from doa.plant.model import load_plant

    p = load_plant("planar_robot")
    x = np.array([*pos, 0.0, 0.0])
    B = p.B_at(x)
    np.testing.assert_allclose(np.linalg.norm(B, axis=0), 1.0)
    for i, motor in enumerate(p.motors):
        direction = (motor - np.array(pos)) / np.linalg.norm(motor - np.array(pos))
        np.testing.assert_allclose(B[:, i], direction)


def test_zoh_is_scipys_cont2discrete_to_the_bit():
    """The same matrix exponential as ``cont2discrete(method="zoh")``: equal bits, ADMIRE and random pairs."""
    from scipy.signal import cont2discrete

    rng = np.random.default_rng(5)
    Ac = np.array([[-0.543, 0.013, 0, 0.978, 0], [0, -0.12, 0.221, 0, -0.966], [0, -10.52, -0.997, 0, 0.617],
                   [2.62, -0.003, 0, -0.506, 0], [0, 0.708, -0.093, 0, -0.213]])  # ADMIRE's A (above)
    pairs = [(Ac, rng.normal(size=(5, 3)), 0.05)]
    pairs += [(rng.normal(size=(n, n)), rng.normal(size=(n, m)), ts)
              for n, m, ts in [(1, 1, 0.1), (3, 2, 0.05), (5, 3, 0.01), (8, 4, 1.0)]]
    for A, B, ts in pairs:
        Ad, Bd = zoh(A, B, ts)
        ref = cont2discrete((A, B, np.eye(len(A)), np.zeros((len(A), B.shape[1]))), ts, method="zoh")
        assert np.array_equal(Ad, ref[0]) and np.array_equal(Bd, ref[1])


def test_loading_a_zoh_plant_does_not_import_scipy_signal():
    import subprocess
    import sys

    code = ("import sys; from doa.plant.model import load_plant; load_plant('admire'); "
            "print('scipy.signal' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
