"""Ray directions in the state space (docs/theory.md §9).

* ``grid:K`` — K equally spaced angles in the plane of two outputs, ``d(θ) = C⁺[cos θ, sin θ]`` normalised.
* ``sphere:K`` — K directions spread quasi-uniformly over the unit sphere of the state space: a scrambled
  Sobol' sequence (scipy.stats.qmc, seeded) pushed through the inverse normal CDF and normalised.
* a directions file (``.npy`` or ``.csv``, one direction per row), normalised.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import JobError

RAY_KINDS = ("grid", "sphere")


@dataclass(frozen=True, eq=False)
class Rays:
    """Unit directions ``D`` (shape (K, n)) with their angle in the output plane (grid rays) or NaN."""

    spec: str
    D: np.ndarray
    theta: np.ndarray
    outputs: tuple[int, int]


def parse_outputs(text: str | None, k: int) -> tuple[int, int]:
    """Parse ``--outputs i,j`` (0-based) for a plant with ``k`` outputs."""
    if text is None:
        return (0, 1)
    try:
        i, j = (int(s) for s in str(text).split(","))
    except ValueError:
        raise JobError(f"--outputs: got {text!r}, expected two output indices 'i,j'") from None
    if not (0 <= i < k and 0 <= j < k and i != j):
        raise JobError(f"--outputs: got {text!r}, expected two distinct indices in 0..{k - 1}")
    return (i, j)


def grid_rays(C: np.ndarray, K: int, outputs: tuple[int, int] = (0, 1)) -> Rays:
    """``K`` rays ``d(θ) = C⁺ e(θ)`` with ``e`` in the plane of ``outputs`` (``C`` shape (k, n))."""
    theta = 2 * np.pi * np.arange(K) / K
    E = np.zeros((K, C.shape[0]))
    E[:, outputs[0]] = np.cos(theta)
    E[:, outputs[1]] = np.sin(theta)
    D = E @ np.linalg.pinv(C).T
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return Rays(f"grid:{K}", D, theta, outputs)


def sphere_rays(n: int, K: int, seed: int) -> Rays:
    """``K`` quasi-uniform unit directions in ``R^n`` from a scrambled Sobol' sequence (seed ``seed``)."""
    from scipy.stats import norm, qmc  # imported here: scipy.stats costs ~0.5 s, grid rays do not need it

    m = max(0, (K - 1).bit_length())  # the first K points of a 2^m scrambled Sobol' sequence
    u = qmc.Sobol(d=n, scramble=True, seed=seed).random_base2(m)[:K]
    u = np.clip(u, 1e-12, 1 - 1e-12)
    D = norm.ppf(u)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return Rays(f"sphere:{K}", D, np.full(K, np.nan), (0, 1))


def file_rays(path: str | Path, n: int) -> Rays:
    """Directions read from a ``.npy`` or ``.csv`` file (one per row, ``n`` columns), normalised."""
    p = Path(path)
    if not p.is_file():
        raise JobError(f"{p}: directions file not found")
    try:
        D = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, delimiter=",", ndmin=2)
    except (ValueError, OSError) as exc:
        raise JobError(f"{p}: cannot read directions: {exc}") from None
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if D.ndim != 2 or D.shape[1] != n:
        raise JobError(f"{p}: directions of width {D.shape[-1]}, expected {n} (the plant's states)")
    if not np.all(np.isfinite(D)):
        raise JobError(f"{p}: directions hold non-finite numbers")
    norms = np.linalg.norm(D, axis=1)
    if np.any(norms == 0):
        raise JobError(f"{p}: row {int(np.argmin(norms)) + 1} is a zero vector, expected a direction")
    return Rays(f"file:{p.name}", D / norms[:, None], np.full(len(D), np.nan), (0, 1))


def make_rays(spec: str, C: np.ndarray, seed: int = 0, outputs: tuple[int, int] = (0, 1),
              directions: str | None = None) -> Rays:
    """Build rays from ``grid:K``, ``sphere:K`` or a directions file."""
    n = C.shape[1]
    if directions is not None:
        return file_rays(directions, n)
    kind, _, count = str(spec).partition(":")
    if kind not in RAY_KINDS:
        raise JobError(f"unknown ray spec {spec!r}; valid: grid:K, sphere:K (K a positive integer)")
    try:
        K = int(count)
    except ValueError:
        raise JobError(f"ray spec {spec!r}: count {count!r} is not an integer") from None
    if K < 1:
        raise JobError(f"ray spec {spec!r}: got {K} rays, expected a positive integer")
    if kind == "grid":
        if C.shape[0] < 2:
            raise JobError("grid rays need a plant with at least two outputs")
        return grid_rays(C, K, outputs)
    return sphere_rays(n, K, seed)
