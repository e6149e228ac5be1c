"""Bounded additive disturbances: ``x+ = A x + B_v v + E w`` with ``w`` in the box ``lo <= w <= hi``.

A plant file declares named sets like faults (``[disturbances.NAME]``: ``lo``, ``hi``, optional ``E``, n×q,
default the identity, and ``description``); :meth:`doa.plant.model.Plant.from_state_space` takes the same
tables.  Several sets named together act together: their sum (:func:`combine`, ``E = [E_1 E_2 ...]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class DisturbanceSet:
    """``{E w : lo <= w <= hi}``: E (n, q), lo, hi (q,)."""

    name: str
    E: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    description: str = ""

    @property
    def q(self) -> int:
        """Number of disturbance inputs."""
        return self.E.shape[1]

    @property
    def zero(self) -> bool:
        """Whether the set is ``{0}`` (every ``E w`` is zero): the nominal loop."""
        width = np.maximum(np.abs(self.lo), np.abs(self.hi))
        return bool(np.all(np.abs(self.E) @ width == 0))

    def range(self, c: np.ndarray) -> tuple[float, float]:
        """``(min, max)`` of ``c'E w`` over the box (closed form)."""
        a = self.E.T @ c
        lo, hi = np.minimum(a * self.lo, a * self.hi), np.maximum(a * self.lo, a * self.hi)
        return float(lo.sum()), float(hi.sum())

    def support(self, Y: np.ndarray) -> np.ndarray:
        """``max_w y'E w`` for every column ``y`` of ``Y`` (n, D): exact."""
        a = self.E.T @ Y  # (q, D)
        return np.maximum(a * self.lo[:, None], a * self.hi[:, None]).sum(axis=0)

    def worst(self, c: np.ndarray) -> np.ndarray:
        """Return a vertex ``w`` maximising ``c'E w`` (q,)."""
        return np.where(self.E.T @ c >= 0, self.hi, self.lo)

    def scaled(self, s: float) -> "DisturbanceSet":
        """Return the set scaled by ``s >= 0`` about the origin."""
        return DisturbanceSet(self.name, self.E, s * self.lo, s * self.hi, self.description)

    def to_dict(self) -> dict:
        """JSON-friendly view (what the configuration hash covers)."""
        return {"name": self.name, "E": self.E.tolist(), "lo": self.lo.tolist(), "hi": self.hi.tolist()}


def combine(sets) -> DisturbanceSet:
    """Return the sum of several sets acting together (``E = [E_1 E_2 ...]``, boxes stacked)."""
    sets = list(sets)
    if len(sets) == 1:
        return sets[0]
    return DisturbanceSet("+".join(s.name for s in sets), np.hstack([s.E for s in sets]),
                          np.concatenate([s.lo for s in sets]), np.concatenate([s.hi for s in sets]),
                          "; ".join(s.description for s in sets if s.description))


__all__ = ["DisturbanceSet", "combine"]
