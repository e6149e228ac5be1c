"""Ray directions in the state space (docs/theory.md §9).

* ``grid:K`` — K equally spaced angles in the plane of two outputs, ``d(θ) = C⁺[cos θ, sin θ]`` normalised.
* ``sphere:K`` — K directions spread quasi-uniformly over the unit sphere of the state space, randomised
  QMC: ``R`` independently scrambled Sobol' sequences (scipy.stats.qmc, seeded; ray ``i`` in set ``i mod R``)
  pushed through the inverse normal CDF and normalised.
* ``strata:K`` — K directions in bands of the NCR's radius, a pilot then Neyman allocation of the rest to
  the bands where the volume's variance comes from (:mod:`doa.estimator.strata`; bound to the job's loops
  by :func:`doa.estimator.strata.bind` when the estimate is resolved).
* a directions file (``.npy`` or ``.csv``, one direction per row), normalised.

:func:`ray_source` checks a specification and returns a :class:`RaySource`, which generates the
directions lazily in chunks of :data:`CHUNK` rays (memory does not grow with the ray count);
:func:`make_rays` materialises every direction at once (small ray sets, tests, benchmarks).  Counts above
:data:`RAY_LIMIT` need ``force``; the ray index is an int32 column, so :data:`RAY_MAX` is a hard limit.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from doa.core.errors import JobError

RAY_SCHEMES: dict[str, "RayScheme"] = {}  # kind -> (check, chunks): a new scheme is one @ray_scheme pair
RAY_LIMIT = 100_000  # rays of one estimate without --force (a results file of ~0.3 KB per row and ray)
RAY_MAX = 2**30  # int32 ray index, and the most points scipy's Sobol' engine draws (2^30)
CHUNK = 4096  # rays generated at once (a power of two: the Sobol' balance needs its first draw to be one)
SEED_MAX = 2**63 - 1


@dataclass(frozen=True)
class RayScheme:
    """A ray scheme ``KIND:K``: its check and its generator.

    ``check(C, K, seed, outputs) -> RaySource`` validates a specification; ``chunks(source, size)`` yields
    ``(first ray index, D, theta)``.
    """

    check: Callable
    chunks: Callable


def ray_scheme(kind: str, check: Callable):
    """Register the decorated ``chunks(source, size)`` generator as scheme ``kind`` with its ``check``."""

    def deco(chunks):
        RAY_SCHEMES[kind] = RayScheme(check, chunks)
        return chunks

    return deco


@dataclass(frozen=True, eq=False)
class Rays:
    """Unit directions ``D`` (shape (K, n)) with their angle in the output plane (grid rays) or NaN."""

    spec: str
    D: np.ndarray
    theta: np.ndarray
    outputs: tuple[int, int]


@dataclass(frozen=True, eq=False)
class RaySource:
    """A checked ray specification that yields its ``count`` directions in chunks (see :meth:`chunks`).

    A pickled source leaves out the rows of a directions file: workers receive each direction with its task.
    """

    spec: str
    kind: str  # grid | sphere | strata | file
    count: int
    n: int
    outputs: tuple[int, int] = (0, 1)
    seed: int = 0
    C: np.ndarray | None = None
    rows: np.ndarray | None = field(default=None, repr=False)  # normalised rows of a directions file
    # grid rays added by refinement (doa.estimator.refine): their angles in units of the base spacing 2π/K,
    # rays K, K+1, ... after the K base rays (``count`` includes them)
    refined: tuple[float, ...] = ()
    design: object = field(default=None, repr=False)  # strata:K: its bands (doa.estimator.strata.Design)

    def __getstate__(self):
        return {**self.__dict__, "rows": None}

    def __setstate__(self, state):
        self.__dict__.update(state)

    def chunks(self, size: int = CHUNK) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Yield ``(first ray index, D, theta)`` for consecutive chunks of at most ``size`` rays."""
        if self.kind in RAY_SCHEMES:
            yield from RAY_SCHEMES[self.kind].chunks(self, size)
        else:  # a directions file
            if self.rows is None:
                raise JobError(f"ray source {self.spec!r} was pickled without its rows (workers get "
                               "directions with their tasks)")
            for start in range(0, self.count, size):
                D = self.rows[start:start + size]
                yield start, D, np.full(len(D), np.nan)

    def materialize(self) -> Rays:
        """Every direction at once (for small ray sets)."""
        parts = list(self.chunks())
        D = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, self.n))
        theta = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0)
        return Rays(self.spec, D, theta, self.outputs)


def parse_outputs(text: str | None, k: int | None = None) -> tuple[int, int]:
    """Parse ``--outputs i,j`` (0-based); with ``k`` (the plant's outputs) check the range too."""
    if text is None:
        return (0, 1)
    try:
        i, j = (int(s) for s in str(text).split(","))
    except ValueError:
        raise JobError(f"--outputs: got {text!r}, expected two output indices 'i,j'") from None
    if k is not None:
        check_outputs((i, j), k)
    elif i == j or i < 0 or j < 0:
        raise JobError(f"--outputs: got {text!r}, expected two distinct non-negative indices")
    return (i, j)


def check_outputs(outputs, k: int) -> None:
    """Two distinct output indices in ``0..k-1``."""
    i, j = outputs
    if not (0 <= i < k and 0 <= j < k and i != j):
        raise JobError(f"outputs: got {i},{j}, expected two distinct indices in 0..{k - 1}")


def _grid_directions(P: np.ndarray, theta: np.ndarray, outputs, k: int) -> np.ndarray:
    E = np.zeros((len(theta), k))
    E[:, outputs[0]] = np.cos(theta)
    E[:, outputs[1]] = np.sin(theta)
    D = E @ P
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return D


def _check_grid(C: np.ndarray, K: int, seed: int, outputs) -> RaySource:
    if C.shape[0] < 2:
        raise JobError("grid rays need a plant with at least two outputs")
    check_outputs(outputs, C.shape[0])
    return RaySource(f"grid:{K}", "grid", K, C.shape[1], tuple(outputs), C=np.asarray(C))


@ray_scheme("grid", _check_grid)
def _grid_chunks(src: RaySource, size: int):
    """``grid:K``: K equally spaced angles in the plane of two outputs, ``d = C⁺ e(θ)`` normalised."""
    P = np.linalg.pinv(src.C).T
    K = src.count - len(src.refined)  # the base rays; refined ones follow at their own angles
    for start in range(0, src.count, size):
        pos = np.arange(start, min(start + size, src.count)).astype(float)
        if src.refined and pos[-1] >= K:
            pos[pos >= K] = np.asarray(src.refined)[pos[pos >= K].astype(np.int64) - K]
        theta = 2 * np.pi * pos / K
        yield start, _grid_directions(P, theta, src.outputs, src.C.shape[0]), theta


def grid_rays(C: np.ndarray, K: int, outputs: tuple[int, int] = (0, 1)) -> Rays:
    """``K`` rays ``d(θ) = C⁺ e(θ)`` with ``e`` in the plane of ``outputs`` (``C`` shape (k, n))."""
    return RaySource(f"grid:{K}", "grid", K, C.shape[1], tuple(outputs), C=C).materialize()


def _sphere_chunks(n: int, K: int, seed: int, size: int):
    """Randomised QMC: ``R`` scrambled Sobol' sets; ray ``i`` is point ``i // R`` of set ``i mod R``.

    Set 0 is scrambled with ``seed`` itself, set ``j > 0`` with the ``j``-th child of ``SeedSequence(seed)``
    (:func:`doa.results.volume.replicates` gives ``R``; the volume's interval is their spread).
    """
    import warnings

    from scipy.stats import norm, qmc  # imported here: scipy.stats costs ~0.5 s, grid rays do not need it

    from doa.results.volume import replicates

    R = replicates(K)
    children = np.random.SeedSequence(seed).spawn(R - 1)
    engines = [qmc.Sobol(d=n, scramble=True, seed=seed)]
    engines += [qmc.Sobol(d=n, scramble=True, seed=np.random.default_rng(c)) for c in children]
    for start in range(0, K, size):
        idx = np.arange(start, min(start + size, K))
        U = np.empty((idx.size, n))
        for j, eng in enumerate(engines):
            mine = idx[idx % R == j]
            if mine.size:
                with warnings.catch_warnings():  # a prefix that is not a power of two: still unbiased
                    warnings.simplefilter("ignore", UserWarning)
                    U[mine - start] = eng.random(mine.size)
        D = norm.ppf(np.clip(U, 1e-12, 1 - 1e-12))
        D /= np.linalg.norm(D, axis=1, keepdims=True)
        yield start, D, np.full(len(D), np.nan)


def _check_sphere(C: np.ndarray, K: int, seed: int, outputs) -> RaySource:
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed <= SEED_MAX:
        raise JobError(f"seed: got {seed!r}, expected an integer in 0..{SEED_MAX}")
    return RaySource(f"sphere:{K}", "sphere", K, C.shape[1], seed=seed)


@ray_scheme("sphere", _check_sphere)
def _sphere_source_chunks(src: RaySource, size: int):
    """``sphere:K``: quasi-uniform directions of the state space (scrambled Sobol', inverse normal CDF)."""
    yield from _sphere_chunks(src.n, src.count, src.seed, size)


def _check_strata(C: np.ndarray, K: int, seed: int, outputs) -> RaySource:
    from doa.estimator.strata import MIN_RAYS

    _check_sphere(C, K, seed, outputs)
    if K < MIN_RAYS:
        raise JobError(f"ray spec 'strata:{K}': got {K} rays, expected at least {MIN_RAYS}")
    return RaySource(f"strata:{K}", "strata", K, C.shape[1], seed=seed)


@ray_scheme("strata", _check_strata)
def _strata_source_chunks(src: RaySource, size: int):
    """``strata:K``: the sphere in bands of the NCR radius, a pilot then Neyman allocation (strata.py)."""
    from doa.estimator.strata import chunks

    yield from chunks(src, size)


def sphere_rays(n: int, K: int, seed: int) -> Rays:
    """``K`` quasi-uniform unit directions in ``R^n`` from a scrambled Sobol' sequence (seed ``seed``)."""
    return RaySource(f"sphere:{K}", "sphere", K, n, seed=seed).materialize()


_ROW_COL = re.compile(r"at row (\d+), column (\d+)")


def _load_rows(p: Path, n: int, limit: int) -> np.ndarray:
    """Read a directions file; errors name the file and the place, never its contents."""
    if p.stat().st_size > limit * n * 64 + 4096:  # a text row of n numbers is far below 64 bytes a number
        raise JobError(f"{p}: directions file of {p.stat().st_size} bytes, expected at most {limit} rows "
                       f"of {n} numbers (use --force for more rays)")
    try:
        with warnings.catch_warnings():  # an empty text file is refused below, not a warning
            warnings.simplefilter("ignore", UserWarning)
            D = np.load(p, allow_pickle=False) if p.suffix == ".npy" else \
                np.loadtxt(p, delimiter=",", ndmin=2)
    except (ValueError, OSError, UnicodeDecodeError, EOFError) as exc:
        where = _ROW_COL.search(str(exc))
        at = f" (row {int(where[1]) + 1}, column {where[2]})" if where else ""
        what = "a .npy array" if p.suffix == ".npy" else "comma-separated numbers, one direction per row"
        raise JobError(f"{p}: cannot read directions{at}: expected {what}") from None
    return np.asarray(D)


def file_rays(path: str | Path, n: int, limit: int = RAY_LIMIT) -> Rays:
    """Directions read from a ``.npy`` or ``.csv`` file (one per row, ``n`` columns), normalised."""
    return file_source(path, n, limit).materialize()


def file_source(path: str | Path, n: int, limit: int = RAY_LIMIT) -> RaySource:
    """Return a :class:`RaySource` of the rows of a directions file (at most ``limit`` rows)."""
    p = Path(path)
    if not p.is_file():
        raise JobError(f"{p}: directions file not found")
    D = _load_rows(p, n, limit)
    if D.size == 0:
        raise JobError(f"{p}: no directions in the file, expected at least one row of {n} numbers")
    if D.dtype.kind not in "iuf":
        raise JobError(f"{p}: directions of type {D.dtype}, expected real numbers")
    D = np.atleast_2d(D.astype(float))
    if D.ndim != 2 or D.shape[1] != n:
        raise JobError(f"{p}: directions of width {D.shape[-1]}, expected {n} (the plant's states)")
    if len(D) > limit:
        raise JobError(f"{p}: {len(D)} directions, expected at most {limit} (use --force for more rays)")
    if not np.all(np.isfinite(D)):
        row = int(np.argmin(np.all(np.isfinite(D), axis=1)))
        raise JobError(f"{p}: row {row + 1} holds non-finite numbers, expected finite numbers")
    scale = np.abs(D).max(axis=1)
    if np.any(scale == 0):
        raise JobError(f"{p}: row {int(np.argmin(scale)) + 1} is a zero vector, expected a direction")
    with np.errstate(over="ignore", under="ignore"):
        norms = np.linalg.norm(D, axis=1)
    extreme = ~np.isfinite(norms) | (norms < 1e-150)  # rows of 1e300 overflow the norm: scale them first
    D[extreme] /= scale[extreme, None]
    norms[extreme] = np.linalg.norm(D[extreme], axis=1)
    return RaySource(f"file:{p.name}", "file", len(D), n, rows=D / norms[:, None])


def ray_count(spec: str) -> tuple[str, int]:
    """Return the kind and count of ``grid:K`` / ``sphere:K`` (range-checked against :data:`RAY_MAX`)."""
    kind, _, count = str(spec).partition(":")
    if kind not in RAY_SCHEMES:
        valid = ", ".join(f"{k}:K" for k in RAY_SCHEMES)
        raise JobError(f"unknown ray spec {spec!r}; valid: {valid} (K a positive integer)")
    if not re.fullmatch(r"[+-]?\d{1,30}", count.strip()):
        raise JobError(f"ray spec {spec!r}: count {count!r} is not an integer")
    K = int(count)
    if K < 1:
        raise JobError(f"ray spec {spec!r}: got {K} rays, expected a positive integer")
    if K > RAY_MAX:
        raise JobError(f"ray spec {spec!r}: got {K} rays, expected at most {RAY_MAX}")
    return kind, K


def ray_source(spec: str, C: np.ndarray, seed: int = 0, outputs: tuple[int, int] = (0, 1),
               directions: str | None = None, force: bool = False) -> RaySource:
    """Check a ray specification (or a directions file) and return its lazy :class:`RaySource`."""
    n = C.shape[1]
    limit = RAY_MAX if force else RAY_LIMIT
    if directions is not None:
        return file_source(directions, n, limit)
    kind, K = ray_count(spec)
    if K > limit:
        raise JobError(f"ray spec {spec!r}: {K} rays is above the limit of {RAY_LIMIT}; "
                       "pass --force to run it")
    return RAY_SCHEMES[kind].check(C, K, seed, outputs)


def make_rays(spec: str, C: np.ndarray, seed: int = 0, outputs: tuple[int, int] = (0, 1),
              directions: str | None = None, force: bool = False) -> Rays:
    """Build every ray of ``grid:K``, ``sphere:K`` or a directions file at once."""
    return ray_source(spec, C, seed, outputs, directions, force).materialize()
