"""The null-controllable region (NCR) of a plant's anti-stable modes, as supporting halfspaces.

For ``x+ = A x + B_v v`` with ``v`` in a compact convex set ``V`` (the controller's admissible virtual
controls, given by ``v_range(c) -> (min, max)`` of ``c'v``), let ``W`` span a left-invariant subspace of
anti-stable modes, ``W A = L W``.  The modal coordinate ``z = W x`` obeys ``z+ = L z + M v`` with
``M = W B_v`` and returns to the origin only from

    NCR_z = { -sum_{k>=0} L^-(k+1) M v_k : v_k in V }       (closed, bounded, convex),

whose support function is ``h(w) = sum_{k>=0} h_V(-M' L^-(k+1)' w)``, a series converging geometrically in
the spectral radius of ``L^-1``.  Every ``w`` gives a supporting halfspace ``w'W x <= h(w)`` of the true
NCR in the state space; a state outside one of them (widened by a margin) cannot be steered to the origin
by any admissible input: certified divergence.  The modes on or inside the unit circle are null-controllable
from everywhere (the NCR is the whole space in them) and contribute no halfspace.

The region is stored as intervals ``lo_i < g_i x < hi_i`` (``hi_i = h(w_i)``, ``lo_i = -h(-w_i)``):

* one per real anti-stable eigenvalue (left eigenvector ``w``): the exact interval in closed form;
* :data:`COMPLEX_PAIRS` antipodal pairs of directions, equally spaced in the plane of each complex
  anti-stable pair ``ρ e^{±iθ}`` (``W = [Re ω; Im ω]``, ``L = ρ R(θ)``).  The image ``M V`` of the input
  set is replaced by an outer polygon from its support values (``v_range`` calls, refined adaptively,
  :func:`image_polygon`), so every support value used is an upper bound of the true one; the series is
  truncated after ``K`` terms and a rigorous geometric tail bound (:func:`series_support`) is added.
  The polygon of ``2 COMPLEX_PAIRS`` halfspaces is an outer approximation of the pair's NCR: the
  divergence test is sound and ``r_ncr`` is an upper bound of the true radius.  ``r_ncr`` takes
  :data:`RADIUS_DENSITY` times more directions (computed once per ray, outside the simulation loop).

Each block's intervals are exact projections of the joint NCR of all anti-stable modes (the block evolves
on its own), so their intersection is an outer approximation of the joint NCR (not the joint set itself:
directions mixing blocks, or two modes of a repeated eigenvalue, would tighten it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from doa.core.errors import DoaError

ANTISTABLE_TOL = 1e-9  # |λ| > 1 + this counts as anti-stable
# Divergence is declared only past the interval widened by this relative margin, so that v a hair
# outside V (QP tolerance ~1e-9 on the allocator rows) cannot produce a false certificate.
DIVERGENCE_MARGIN = 1e-6
COMPLEX_PAIRS = 32  # antipodal direction pairs per complex anti-stable pair (64 halfspaces)
IMAGE_SAMPLES = 64  # first support samples of M V (v_range calls: half of these) for its outer polygon
POLYGON_TOL = 1e-9  # ... refined until every vertex is within this fraction of the polygon's size of M V
RADIUS_DENSITY = 8  # r_ncr uses this many times more directions than the divergence test
TAIL_TOL = 1e-12  # the series stops when its tail bound is below this fraction of the smallest partial sum
MAX_TERMS = 200_000  # ... or after this many terms (the tail bound is added in either case)


@dataclass(frozen=True, eq=False)
class NullControllableRegion:
    """Intervals ``lo_i < W_i x < hi_i`` (``W`` rows, shape (q, n)) that every null-controllable state meets.

    ``eigenvalues[i]`` is the anti-stable eigenvalue whose block row ``i`` belongs to (complex for the
    direction rows of a complex pair).
    """

    W: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    eigenvalues: np.ndarray
    radius_rows: tuple | None = None  # (W, lo, hi) of denser supporting intervals used by radius() only

    def __post_init__(self):
        width = self.hi - self.lo
        object.__setattr__(self, "_lo_out", self.lo - DIVERGENCE_MARGIN * width)
        object.__setattr__(self, "_hi_out", self.hi + DIVERGENCE_MARGIN * width)

    @property
    def volume(self) -> float:
        """Volume of the NCR when it is a bounded parallelotope (every mode real and anti-stable), else inf.

        ``{lo < W x < hi}`` with ``W`` square and invertible: ``prod(hi - lo) / |det W|`` (the control variate
        of the volume estimate, :mod:`doa.results.volume`).
        """
        n = self.W.shape[1]
        if self.W.shape[0] != n or self.radius_rows is not None or np.iscomplexobj(self.eigenvalues) and \
                np.any(np.abs(np.imag(self.eigenvalues)) > 0):
            return np.inf
        det = abs(float(np.linalg.det(self.W)))
        return float(np.prod(self.hi - self.lo) / det) if det > 0 else np.inf

    @property
    def empty(self) -> bool:
        """True when the plant has no anti-stable mode (the NCR is the whole space)."""
        return self.W.shape[0] == 0

    def left(self, x: np.ndarray) -> bool:
        """Whether ``x`` is certainly outside the NCR (certified divergence)."""
        z = self.W @ x
        return bool(np.any(z <= self._lo_out) or np.any(z >= self._hi_out))

    def radius(self, d: np.ndarray) -> float:
        """``r_ncr(d)``: the largest ``r`` with ``r d`` inside every interval (``inf`` if no mode is excited).

        An upper bound of the true NCR radius along ``d`` (the intervals contain the true NCR).
        """
        r = np.inf
        for wd, lo, hi in zip(self.W @ d, self.lo, self.hi, strict=True):
            if wd > 1e-12:
                r = min(r, hi / wd)
            elif wd < -1e-12:
                r = min(r, lo / wd)
        if self.radius_rows is not None:
            W, lo, hi = self.radius_rows
            wd = W @ d
            with np.errstate(divide="ignore", invalid="ignore"):
                cand = np.where(wd > 1e-12, hi / wd, np.where(wd < -1e-12, lo / wd, np.inf))
            r = min(r, float(cand.min()))
        return float(r)


def null_controllable_region(A: np.ndarray, Bv: np.ndarray, v_range,
                             pairs: int = COMPLEX_PAIRS, dist=None) -> NullControllableRegion:
    """NCR intervals for the anti-stable modes of ``A`` with ``v`` in a set given by ``v_range``.

    ``v_range(c) -> (min, max)`` of ``c'v`` over the admissible virtual controls (an LP for a feasible
    region, closed form for the attainable zonotope).  Real modes first (in ``numpy.linalg.eig`` order),
    then ``pairs`` direction rows (intervals) per complex pair.

    ``dist`` (a :class:`~doa.plant.disturbances.DisturbanceSet`, ``x+ = A x + B_v v + E w``) gives the
    robust NCR (docs/theory.md §14): a real mode's input range ``[g_min, g_max]`` shrinks to
    ``[g_min + e_max, g_max + e_min]`` (``[e_min, e_max]`` the range of ``w_l'E w``), a complex pair's support
    ``h(y)`` to ``h(y) - S_W(-y)`` with ``S_W`` the disturbance's series, bounded from below.  Outside it some
    admissible disturbance sequence makes every controller diverge.
    """
    lam, vecs = np.linalg.eig(A.T)
    rows, los, his, eigs = [], [], [], []
    for i in np.flatnonzero((np.abs(lam) > 1 + ANTISTABLE_TOL) & (np.abs(lam.imag) < 1e-12)):
        lr = float(lam[i].real)
        w = np.real(vecs[:, i])
        w = w / np.linalg.norm(w)
        gmin, gmax = v_range(Bv.T @ w)
        if dist is not None:
            emin, emax = dist.range(w)
            gmin, gmax = gmin + emax, gmax + emin
            if gmin >= gmax:
                raise DoaError(f"disturbance {dist.name!r} overpowers the admissible controls along mode "
                               f"λ = {lr:.4g} (its range {emax - emin:.4g} exceeds theirs): the robust "
                               "domain is empty")
        if lr > 1:
            lo, hi = -gmax / (lr - 1), -gmin / (lr - 1)
        else:  # λ < -1: two-step map, interval ((|λ| gmin - gmax), (|λ| gmax - gmin)) / (λ² - 1)
            a = abs(lr)
            lo, hi = (a * gmin - gmax) / (lr * lr - 1), (a * gmax - gmin) / (lr * lr - 1)
        _check_origin(lo, hi, f"{lr:.4g}")
        rows.append(w)
        los.append(lo)
        his.append(hi)
        eigs.append(lr)
    n = A.shape[0]
    W, lo, hi = np.array(rows).reshape(-1, n), np.array(los), np.array(his)
    eigs = np.array(eigs)
    cpx = np.flatnonzero((np.abs(lam) > 1 + ANTISTABLE_TOL) & (lam.imag >= 1e-12))
    if cpx.size == 0:
        return NullControllableRegion(W, lo, hi, eigs)
    blocks = [_complex_block(lam[i], vecs[:, i], Bv, v_range, pairs, dist) for i in cpx]
    loop = [(g[::RADIUS_DENSITY], a[::RADIUS_DENSITY], b[::RADIUS_DENSITY]) for g, a, b in blocks]
    dense = tuple(np.concatenate([b[j] for b in blocks]) for j in range(3))
    eigs = np.concatenate([eigs.astype(complex)] + [np.full(pairs, lam[i]) for i in cpx])
    return NullControllableRegion(np.vstack([W] + [b[0] for b in loop]),
                                  np.concatenate([lo] + [b[1] for b in loop]),
                                  np.concatenate([hi] + [b[2] for b in loop]), eigs, radius_rows=dense)


def _check_origin(lo: float, hi: float, what: str) -> None:
    if not lo < 0 < hi:
        raise DoaError(f"the origin is not inside the null-controllable region of mode λ = {what} "
                       f"(interval ({lo:.4g}, {hi:.4g})): the admissible virtual controls cannot hold it")


def complex_basis(lam: complex, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real basis ``(W, L)`` of a complex pair with left eigenvector ``ω`` (``ω A = λ ω``).

    ``W = [Re ω; Im ω]`` (phase chosen so the rows are orthogonal, unit Frobenius norm) and ``L = ρ R(θ)``,
    so that ``W A = L W``.
    """
    a, b = omega.real, omega.imag
    phi = 0.5 * np.arctan2(-2 * (a @ b), a @ a - b @ b)
    omega = omega * np.exp(1j * phi)
    W = np.vstack([omega.real, omega.imag])
    W /= np.linalg.norm(W)
    L = np.array([[lam.real, -lam.imag], [lam.imag, lam.real]])
    return W, L


def image_polygon(M: np.ndarray, v_range, samples: int = IMAGE_SAMPLES, tol: float = POLYGON_TOL,
                  max_calls: int = 4096) -> np.ndarray:
    """Vertices (p, 2) of an outer polygon of ``M V`` (shape (2, d) ``M``) from its support values.

    ``v_range(M' e)`` gives the support ``h`` in ``e`` and ``-e``.  Each line ``e_j' q = h(e_j)`` supports
    ``M V``, so the polygon ``{q : e_j' q <= h(e_j) for all sampled j}`` contains ``M V`` and its vertices
    are the meeting points of consecutive lines.  Starting from ``samples`` equally spaced angles, every
    interval whose vertex lies outside the support line at the interval's mid angle by more than
    ``tol max|q|`` is split there (one ``v_range`` call serves an interval and its antipode), until none
    does (or ``max_calls``): the polygon's excess over ``M V`` is then of that order, never negative.
    """

    def sample(psi):
        lo_, hi_ = np.array([v_range(M.T @ np.array([np.cos(a), np.sin(a)])) for a in psi]).reshape(-1, 2).T
        return hi_, -lo_  # h(psi), h(psi + pi)

    half = max(samples // 2, 2)
    ang = np.pi * np.arange(half) / half  # half angles in [0, π); the full set adds π
    hp, hn = sample(ang)
    todo = np.ones(half, dtype=bool)  # interval k: (ang[k], ang[k+1]) and its antipode
    calls = half
    while todo.any() and calls < max_calls:
        nxt = np.append(ang[1:], np.pi)
        k = np.flatnonzero(todo & (nxt - ang > 1e-10))
        if k.size == 0:
            break
        mid = 0.5 * (ang[k] + nxt[k])
        mp, mn = sample(mid)
        calls += k.size
        q = _vertices(ang, hp, hn)
        R = float(np.linalg.norm(q, axis=1).max())
        e = np.column_stack([np.cos(mid), np.sin(mid)])
        excess = np.maximum(np.einsum("ij,ij->i", e, q[k]) - mp, np.einsum("ij,ij->i", -e, q[k + half]) - mn)
        bad = excess > tol * max(R, 1e-300)
        order = np.argsort(np.concatenate([ang, mid]), kind="stable")
        ang = np.concatenate([ang, mid])[order]
        hp, hn = np.concatenate([hp, mp])[order], np.concatenate([hn, mn])[order]
        # children of an interval split here: pending again only if its mid-angle excess was too large
        child = np.concatenate([todo, bad])
        child[k] = bad
        todo, half = child[order], ang.size
    return _vertices(ang, hp, hn)


def _vertices(ang, hp, hn) -> np.ndarray:
    """Meeting points of consecutive support lines at the full angle set ``ang ∪ ang + π``."""
    a = np.concatenate([ang, ang + np.pi])
    h = np.concatenate([hp, hn])
    E = np.column_stack([np.cos(a), np.sin(a)])
    E2, h2 = np.roll(E, -1, axis=0), np.roll(h, -1)
    det = E[:, 0] * E2[:, 1] - E[:, 1] * E2[:, 0]  # sin of the angle step > 0
    return np.column_stack([(h * E2[:, 1] - h2 * E[:, 1]) / det, (E[:, 0] * h2 - E2[:, 0] * h) / det])


def series_support(L: np.ndarray, Y: np.ndarray, support, tol: float = TAIL_TOL,
                   max_terms: int = MAX_TERMS) -> tuple[np.ndarray, float, int]:
    """Upper bounds of ``sum_{k>=0} support(-L^-(k+1)' w)`` for the columns ``w`` of ``Y`` (q, D).

    ``support(Y) -> (D,)`` is a support function (positively homogeneous, ``|support(y)| <= R |y|``,
    ``R = support.radius``).  With ``β = ||L^-m|| < 1`` for the smallest such ``m``, the terms from ``K`` on
    are bounded by ``R / (1 - β) sum_{s < m} |L^-(K+s+1)' w|``, added to the partial sum.

    Returns the bounds (D,), the largest tail bound added and the number of terms summed.
    """
    Linv_T = np.linalg.inv(L).T
    m, P = 1, Linv_T.copy()
    while np.linalg.norm(P, 2) >= 1.0:
        m, P = m + 1, P @ Linv_T
        if m > 10_000:
            raise DoaError(f"the anti-stable block's inverse powers do not contract (||L^-{m}|| >= 1): "
                           "no NCR series")
    beta = float(np.linalg.norm(P, 2))
    total = np.zeros(Y.shape[1])
    Yk = Linv_T @ Y
    R = float(support.radius)
    for k in range(max_terms):
        total += support(-Yk)
        if k % 16 == 15 or k == max_terms - 1:
            tail = _tail(Yk, Linv_T, m, R, beta)
            if np.all(tail <= tol * np.maximum(np.abs(total), 1e-300)) or k == max_terms - 1:
                return total + tail, float(tail.max()), k + 1
        Yk = Linv_T @ Yk
    raise AssertionError("unreachable")  # pragma: no cover


def _tail(Yk, Linv_T, m, R, beta):
    """Bound of the terms after the one of ``Yk`` (columns ``L^-(k+1)' w``)."""
    acc = np.zeros(Yk.shape[1])
    Ys = Yk
    for _ in range(m):
        Ys = Linv_T @ Ys
        acc += np.linalg.norm(Ys, axis=0)
    return R * acc / (1 - beta)


class PolygonSupport:
    """Support function of the convex hull of ``vertices`` (p, 2), vectorised over columns."""

    def __init__(self, vertices: np.ndarray):
        self.V = vertices
        self.radius = max(float(np.linalg.norm(vertices, axis=1).max()), 0.0)

    def __call__(self, Y: np.ndarray) -> np.ndarray:
        """``max_j v_j' y`` for every column ``y`` of ``Y`` (2, D)."""
        return (self.V @ Y).max(axis=0)


def _complex_block(lam: complex, omega: np.ndarray, Bv: np.ndarray, v_range, pairs: int, dist=None):
    """Rows ``(g (RADIUS_DENSITY pairs, n), lo, hi)`` of one complex anti-stable pair's NCR polygon."""
    W, L = complex_basis(lam, omega)
    support = PolygonSupport(image_polygon(W @ Bv, v_range))
    pairs *= RADIUS_DENSITY
    ang = np.pi * np.arange(2 * pairs) / pairs  # 2 pairs directions, antipodes at index + pairs
    Y = np.vstack([np.cos(ang), np.sin(ang)])
    h, _, _ = series_support(L, Y, support)
    if dist is not None:  # h(y) - S_W(-y): the antipode of direction j is j + pairs (mod 2 pairs)
        sw = disturbance_series_lower(L, W, Y, dist)
        h = h - np.roll(sw, pairs)
    hi, lo = h[:pairs], -h[pairs:]
    for a, b in zip(lo, hi, strict=True):
        _check_origin(a, b, f"{lam:.4g}")
    return Y[:, :pairs].T @ W, lo, hi


def disturbance_series_lower(L: np.ndarray, W: np.ndarray, Y: np.ndarray, dist, terms: int = 4000
                             ) -> np.ndarray:
    """Lower bounds of ``S_W(y) = sum_{k>=0} h_{W E 𝒲}(-L^-(k+1)' y)`` for the columns of ``Y`` (2, D).

    Exact support of the box per term (:meth:`DisturbanceSet.support` of ``W' c``); the partial sum minus the
    tail bound of :func:`series_support` (the terms' magnitudes are at most ``R |L^-(k+1)' y|``).
    """
    Linv_T = np.linalg.inv(L).T
    m, P = 1, Linv_T.copy()
    while np.linalg.norm(P, 2) >= 1.0:
        m, P = m + 1, P @ Linv_T
    beta = float(np.linalg.norm(P, 2))
    R = float(np.linalg.norm(np.abs(W @ dist.E) @ np.maximum(np.abs(dist.lo), np.abs(dist.hi))))
    total = np.zeros(Y.shape[1])
    Yk = Linv_T @ Y
    for k in range(terms):
        total += dist.support(W.T @ -Yk)
        if k % 16 == 15:
            tail = _tail(Yk, Linv_T, m, R, beta)
            if np.all(tail <= TAIL_TOL * np.maximum(np.abs(total), 1e-300)):
                return total - tail
        Yk = Linv_T @ Yk
    return total - _tail(Yk, Linv_T, m, R, beta) - R * np.linalg.norm(Yk, axis=0)  # Yk: the next term
