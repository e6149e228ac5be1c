"""Where a ray search runs next: the bisection's own radii, and a model of the boundary that picks among them.

The plain bisection of ``[0, r_ncr]`` (:func:`path_end`) visits fixed radii, and its final bracket is fixed by
which of them converge.  If the converging radii along a ray form an interval, *any* order of runs over
those radii that settles the final bracket ends on the same bracket; the bisection's order is only the best
one when nothing else is known.  :func:`steer` picks the radii with a model of the time a run takes.

**The model** (docs/performance.md §0b).  Near the boundary ``R`` of the domain on a ray, a run from
``r = R - δ`` spends a long time close to the boundary before it either converges or leaves the NCR: the
distance from the boundary grows by the plant's largest unstable eigenvalue magnitude ``λ`` per step, so
the steps a run takes grow like

    T(r) ≈ a - ln|R - r| / ln λ     (the same ``a`` for runs on one side of ``R``).

Two converging runs ``r1 < r2`` with steps ``T1 < T2`` then give ``R - r2 = (r2 - r1) ρ / (1 - ρ)``,
``ρ = λ^-(T2 - T1)``, and two diverging runs give ``R`` from above in the same way.  The slope ``1 / ln λ``
comes from the plant, not from a fit (mimo2x5: 34.0 steps per decade of ``R - r`` predicted, 27–35 seen on
the stuck actuator's rays).  Where the model is silent (steps not growing, ``λ <= 1``, fewer than two
runs on a side) the next run is the plain bisection's next radius.

**Only the choice of radii changes.**  Every radius run is one the bisection could visit (an end of the
final bracket a boundary at the predicted ``R`` would give), the bracket is the bisection's, and the caller
(:func:`doa.estimator.bisection.search_ray`) still simulates both final ends and falls back to the plain
bisection when anything contradicts the interval assumption.  A model that keeps overshooting is dropped
for the rest of the ray (:data:`MAX_OVERSHOOTS`), and the model steps of one ray are at most the radii
the plain bisection still needed when they began, so a ray costs at most twice its plain count.
"""

from __future__ import annotations

import math

import numpy as np

MAX_HALVINGS = 60  # bisection steps from r_lo = 0 before the ray is given up as undecided
MAX_OVERSHOOTS = 3  # model steps that did not converge (the model overshot) before the model is dropped
MIN_STEP_GAIN = 2  # two runs on a side whose step counts differ by less than this say nothing


def path_end(r_lo: float, r_hi: float, tol: float, r_b: float) -> tuple[float, float]:
    """Return the final bracket of a bisection of ``[r_lo, r_hi]`` if exactly the radii ``<= r_b`` converge.

    Computed with the bisection's own arithmetic, so the radii are the ones it would simulate:
    ``path_end(0, r_ncr, tol, r_ncr)`` is ``(r_ncr (1 - 2^-k), r_ncr)`` with ``2^-k <= tol``.
    """
    return _path(r_lo, r_hi, tol, r_b)[:2]


def path_length(r_lo: float, r_hi: float, tol: float, r_b: float) -> int:
    """Return how many radii that bisection simulates (the plain count :func:`path_end`'s path takes)."""
    return _path(r_lo, r_hi, tol, r_b)[2]


def _path(r_lo: float, r_hi: float, tol: float, r_b: float) -> tuple[float, float, int]:
    r_lo, r_hi, n, _ = _walk(r_lo, r_hi, tol, lambda r: r <= r_b)
    return r_lo, r_hi, n


def _walk(r_lo: float, r_hi: float, tol: float, converges) -> tuple[float, float, int, float | None]:
    """Bisect ``[r_lo, r_hi]`` with the bisection's arithmetic, ``converges(r)`` deciding each midpoint.

    ``converges`` returns ``None`` to stop at a midpoint: the result is then the bracket before it, the
    count so far (that midpoint included) and the midpoint; otherwise the final bracket, the count, ``None``.
    """
    n = 0
    while r_hi - r_lo > tol * r_hi:
        if r_lo == 0 and n >= MAX_HALVINGS:
            break
        r = 0.5 * (r_lo + r_hi)
        n += 1
        side = converges(r)
        if side is None:
            return r_lo, r_hi, n, r
        if side:
            r_lo = r
        else:
            r_hi = r
    return r_lo, r_hi, n, None


def next_radius(lo: float, hi: float, r_ncr: float, tol: float) -> tuple[float | None, int]:
    """Return the plain bisection's first radius ``lo`` / ``hi`` do not imply, and its runs from there.

    A radius ``<= lo`` is implied to converge and one ``>= hi`` not to (the interval assumption), as in
    :class:`doa.estimator.bisection._Known`.  ``(None, 0)``: the bisection's final bracket is settled.
    """
    r_lo, r_hi, _, first = _walk(0.0, r_ncr, tol, lambda r: True if r <= lo else (False if r >= hi else None))
    if first is None:
        return None, 0
    return first, path_length(r_lo, r_hi, tol, first)  # the bisection's runs from here, ``first`` the first


def steps_per_e_fold(A: np.ndarray) -> float | None:
    """Return ``1 / ln λ``, ``λ`` the largest eigenvalue magnitude of ``A`` (``None``: no unstable mode)."""
    lam = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    return 1.0 / math.log(lam) if lam > 1.0 + 1e-9 else None


def predict(conv: list[tuple[float, int]], div: list[tuple[float, int]], lo: float, hi: float,
            b: float) -> float | None:
    """Return the boundary radius the model gives from the runs next to it, in ``(lo, hi)``, or ``None``.

    ``conv`` / ``div``: ``(radius, steps)`` of the converging / diverging runs, sorted by radius.  The two
    converging runs closest below and the two diverging runs closest above each give an estimate (module
    docstring); where both do, their mean.
    """
    found = []
    if len(conv) >= 2:
        (r1, t1), (r2, t2) = conv[-2], conv[-1]
        if t2 - t1 >= MIN_STEP_GAIN:
            rho = math.exp(-(t2 - t1) / b)
            found.append(r2 + (r2 - r1) * rho / (1.0 - rho))
    if len(div) >= 2:
        (r1, t1), (r2, t2) = div[0], div[1]
        if t1 - t2 >= MIN_STEP_GAIN:
            rho = math.exp(-(t1 - t2) / b)
            found.append(r1 - (r2 - r1) * rho / (1.0 - rho))
    found = [R for R in found if lo < R < hi]
    return sum(found) / len(found) if found else None


def steer(run, known, steps: dict[float, tuple[str, int]], r_ncr: float, tol: float, b: float | None,
          converged: str, diverged: str) -> int:
    """Run radii of the bisection until its final bracket is settled; return how many the model chose.

    ``run(r)`` simulates ``r`` (recalled if run before) and updates ``known`` (``lo`` / ``hi``: the largest
    converging and smallest non-converging radius run); ``steps``: radius -> (outcome, steps of its first
    run) of the runs so far.  Stops early, leaving the rest to the bisection, when a run is neither
    in nor out of the domain (a failed solve).
    """
    chosen = overshoots = 0
    budget = None
    while True:
        lo, hi = known.lo, known.hi
        nxt, left = next_radius(lo, hi, r_ncr, tol)
        if nxt is None:
            return chosen
        q, modelled = None, False
        if b is not None and overshoots < MAX_OVERSHOOTS and (budget is None or chosen < budget):
            conv = sorted((r, t) for r, (o, t) in steps.items() if o == converged and r <= lo)
            div = sorted((r, t) for r, (o, t) in steps.items() if o == diverged and r >= hi)
            R = predict(conv, div, lo, hi, b)
            if R is not None:
                a, c = path_end(0.0, r_ncr, tol, R)
                q = a if a > lo else c
                if not lo < q < hi:
                    q = None
        if q is None:
            q = nxt
        else:
            modelled, budget = True, left if budget is None else budget
            chosen += 1
        out = run(q)
        if known.lo < q and known.hi > q:  # neither in nor out: leave it to the bisection
            return chosen
        if modelled and out != converged:
            overshoots += 1
