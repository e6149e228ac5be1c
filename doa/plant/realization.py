"""State-space realizations built from model data.

Two builders:

* :func:`transfer_matrix_ss` — a discrete transfer matrix whose elements are first-order lags with input
  delays, ``G_ij(z) = b_ij z^{-k_ij} / (z - a_ij)``, realised with one lag state per non-zero element and one
  shared delay line per input (the longest delay that input needs).  For the paper's eq. 34 this gives the
  minimal 14-state realization ``y11, y12, y21, y22, v1[t-1..t-7], v2[t-1..t-3]``.
* :func:`zoh` — zero-order-hold discretisation of a continuous-time ``(A, B)`` pair (cont2discrete's formula).

and the position-dependent effectiveness of a cable robot, :func:`cable_effectiveness` (paper eq. 31).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class StateSpace:
    """Discrete-time ``x(t+1) = A x + B v``, ``y = C x``.

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, d)
    C : ndarray, shape (k, n)
    state_names : tuple of str, length n
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    state_names: tuple[str, ...]


def transfer_matrix_ss(gain, pole, delay) -> StateSpace:
    """Realise ``G_ij(z) = gain_ij z^{-delay_ij} / (z - pole_ij)``.

    Parameters
    ----------
    gain, pole : array_like, shape (k, d)
        Element gains and poles; an element with zero gain is absent.
    delay : array_like of int, shape (k, d)
        Input delays (samples, >= 0) in the numerator of each element.

    Returns
    -------
    StateSpace
        States ordered as lag states ``y{i}{j}`` (row-major over present elements; ``y_ij`` is the part
        of output ``i`` driven by input ``j``), then per input ``j`` its delay line
        ``v{j}[t-1] … v{j}[t-K_j]`` with ``K_j`` the largest delay of input ``j``.
    """
    gain = np.asarray(gain, dtype=float)
    pole = np.asarray(pole, dtype=float)
    delay = np.asarray(delay)
    k, d = gain.shape
    present = [(i, j) for i in range(k) for j in range(d) if gain[i, j] != 0.0]
    depth = [max([int(delay[i, j]) for i, jj in present if jj == j] or [0]) for j in range(d)]
    n_lag = len(present)
    offset = np.concatenate([[n_lag], n_lag + np.cumsum(depth)]).astype(int)  # start of each delay line
    n = int(offset[-1])
    A = np.zeros((n, n))
    B = np.zeros((n, d))
    C = np.zeros((k, n))
    names = [f"y{i + 1}{j + 1}" for i, j in present]
    for j in range(d):
        names += [f"v{j + 1}[t-{s}]" for s in range(1, depth[j] + 1)]
        if depth[j]:
            B[offset[j], j] = 1.0  # v_j[t-1](t+1) = v_j(t)
        for s in range(1, depth[j]):
            A[offset[j] + s, offset[j] + s - 1] = 1.0  # shift register
    for row, (i, j) in enumerate(present):
        A[row, row] = pole[i, j]
        C[i, row] = 1.0
        kij = int(delay[i, j])
        if kij == 0:
            B[row, j] = gain[i, j]
        else:
            A[row, offset[j] + kij - 1] = gain[i, j]  # y_ij(t+1) = a y_ij(t) + b v_j(t - k)
    return StateSpace(A, B, C, tuple(names))


def zoh(A, B, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``dx/dt = A x + B v`` at sampling time ``Ts`` (s).

    ``expm(Ts [[A, B], [0, 0]]) = [[Ad, Bd], [0, I]]``, the matrix scipy's ``cont2discrete(method="zoh")``
    builds and exponentiates, so the result is the same to the bit (tested); scipy.signal itself is not
    imported (with scipy.stats it costs about 2 s of CPU in every process that loads a ZOH plant).
    """
    from scipy.linalg import expm

    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n, m = A.shape[0], B.shape[1]
    em = np.vstack((np.hstack((A, B)), np.zeros((m, n + m))))
    ms = expm(Ts * em)[:n, :]
    return ms[:, :n], ms[:, n:]


def cable_effectiveness(motors: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Columns ``(p_i - X) / |p_i - X|`` of the planar robot's effectiveness (paper eq. 31), shape (2, m)."""
    diff = motors - position[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):  # on a motor: NaN columns, caught by the caller
        return (diff / np.linalg.norm(diff, axis=1, keepdims=True)).T
