"""Duplicate and parallel constraint rows merged exactly, keeping the tighter bound.

The FCA-MPC constraint ``lo <= kron(I_N, F_h) z <= hi`` has one row per healthy actuator and horizon step;
two actuators with the same column of ``B`` (and the same weight) have the same row of the pseudo-inverse
``F_h``, so the QP carries every such row twice.  Both rows are active together, and an active set holding
both has a singular ``G_A P⁻¹ G_A'``: the exact active-set cache (:mod:`doa.qp.fastqp`) cannot use it and
every such step fell to the general backend (about 1 ms per step on a plant of six modes with two
identical actuators each, against ~10 µs on mimo2x5).

:func:`merge_parallel_rows` replaces every group of parallel rows ``g_j = α_j g`` (``α_j`` of either sign)
by its first row ``g`` with the intersection of their bounds, ``max_j lo_j/α_j <= g z <= min_j hi_j/α_j``
(bounds swapped where ``α_j < 0``): the same feasible set, so the same QP and the same optimum.  Rows are
parallel when their directions, each scaled to unit largest entry with a positive first nonzero entry,
agree to ``PARALLEL_TOL`` in every entry (rounding of rows that are equal in exact arithmetic, as the
pseudo-inverse rows of identical actuators).  A row in no group is returned unchanged, bit for bit.
"""

from __future__ import annotations

import numpy as np

PARALLEL_TOL = 1e-12  # rows whose normalised directions differ by less than this (every entry) are parallel


def merge_parallel_rows(G: np.ndarray, lo: np.ndarray, hi: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(G', lo', hi', keep)``: ``G`` less parallel duplicates, the tighter bounds, kept rows.

    When no two rows are parallel the inputs themselves are returned (``keep`` every index).
    """
    G = np.asarray(G, dtype=float)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    q = G.shape[0]
    scale = np.abs(G).max(axis=1)
    nz = scale > 0
    first = (np.abs(G) > 0).argmax(axis=1)  # first nonzero entry (0 for a zero row)
    sign = np.where(G[np.arange(q), first] < 0, -1.0, 1.0)
    s = np.where(nz, sign * scale, 1.0)  # g_i = s_i d_i with d_i the normalised direction
    D = G / s[:, None]
    order = np.lexsort(np.round(D / PARALLEL_TOL / 16).T[::-1])  # near-equal directions sorted together
    group = np.arange(q)
    for a, b in zip(order[:-1], order[1:], strict=True):
        if nz[a] and nz[b] and np.abs(D[a] - D[b]).max() <= PARALLEL_TOL:
            group[b] = group[a]
    # (a pair within PARALLEL_TOL that the rounded keys put apart stays unmerged: the QP is unchanged anyway)
    if np.unique(group).size == q:
        return G, lo, hi, np.arange(q)
    keep = []
    lo2, hi2 = lo.copy(), hi.copy()
    for g in np.unique(group):
        members = np.flatnonzero(group == g)
        i = members.min()
        keep.append(i)
        for j in members:
            if j == i:
                continue
            alpha = s[j] / s[i]  # g_j = alpha g_i
            lj, hj = (lo[j] / alpha, hi[j] / alpha) if alpha > 0 else (hi[j] / alpha, lo[j] / alpha)
            lo2[i], hi2[i] = max(lo2[i], lj), min(hi2[i], hj)
    keep = np.array(sorted(keep))
    return G[keep], lo2[keep], hi2[keep], keep
