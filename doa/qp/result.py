"""What a QP backend returns (:mod:`doa.qp.backend`): the solution, its status and its active set."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class QPResult(NamedTuple):
    """One solve: primal ``x``, ``status``, active sides of the ``G`` rows and of the box, limit hit."""

    x: np.ndarray
    status: str
    sides: np.ndarray | None
    box_sides: np.ndarray | None
    limit: bool = False


def sides_from_multipliers(z_lo: np.ndarray, z_hi: np.ndarray, s_lo: np.ndarray, s_hi: np.ndarray
                           ) -> np.ndarray:
    """Return the active sides (int8) of an interior-point solution: multiplier above slack.

    ``+1`` where ``z_hi > s_hi``, ``-1`` where ``z_lo > s_lo`` (the lower side wins a tie of both), else 0.
    """
    sides = np.zeros(z_lo.shape[0], dtype=np.int8)
    sides[z_hi > s_hi] = 1
    sides[z_lo > s_lo] = -1
    return sides
