"""Adaptive grid rays: refine a slice where the boundary between neighbouring rays is uncertain.

``--refine M`` (job key ``refine``; 0, the default, is off) adds at most ``M`` rays to ``grid:K`` after the K
base rays are searched, in rounds (docs/theory.md §9b).  Each round looks at every gap between angular
neighbours (cyclically, in the output plane; every (fault, controller) loop of the estimate) and calls a gap
**uncertain** when, for at least one loop,

1. the two rays' statuses differ (class 2), or one of them is ``capped``, ``undecided`` or
   ``solver_failed`` (:data:`UNCERTAIN`; class 1), or
2. their radii in the output plane ``ρ = |(y_i, y_j)|`` jump: ``|ρ_a − ρ_b| / max(ρ_a, ρ_b) > JUMP``, unless
   the gap is straight (both ends within ``STRAIGHT tol`` of their radius from the lines of the chords
   beside the gap: one edge seen obliquely, whose radii jump where the polygon is exact), or
3. the boundary bends inside the gap: the two neighbouring chords, extended forward, meet at a point ``q``
   inside the gap's sector, and the triangle ``(p_a, q, p_b)`` — the area a corner there would add to (or
   cut from) the polygon — exceeds ``tol`` times the loop's slice area (``tol``: the bisection tolerance,
   which already allows a relative area error of about ``2 tol``; a gap estimated below it is below the
   resolution of the rays themselves).

The uncertain gaps are ranked by tier — statuses differ; an uncertain status; a bend (by its triangle over
``tol`` times the area); a jump only (by the jump over :data:`JUMP`) — and within a tier by score (the
largest over the loops), then angle.  A bend is ranked above a jump: on a straight edge the radii jump where
the polygon is already exact, and the bend's triangle is the model of the error a corner makes.  The first
gaps, up to half the budget left (:data:`SHARE`, rounded up), each get one new ray at their mid-angle; a gap
narrower than ``2^(1 − MAX_LEVEL)`` base spacings is not split (refined rays are at least
``2π / (K 2^MAX_LEVEL)`` apart).  The rounds end when the budget is used or no uncertain gap can be split.
Every loop gets every refined ray (the directions stay paired across controllers and faults, as the base
rays are).

A refined ray is an ordinary certified ray (same bisection, same row) with index ``K, K+1, ...`` in the order
it was added and its round in the ``refine_round`` column (0 for the base rays).  The choice of a round is a
function of the stored rows of the rays before it only, so a resumed run plans the same directions (checked:
a stored refined row whose angle differs from the plan is an error).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from doa.core.errors import JobError, ResultsError

REFINE_MAX = 4096  # extra rays at most (a budget above it: refine the base grid instead, grid:K)
JUMP = 0.05  # relative jump of neighbouring radii in the output plane that makes a gap uncertain (5 %)
MAX_LEVEL = 6  # a base gap is halved at most 6 times: refined rays are at least 2π/(64 K) apart
# a jump on a straight edge is no uncertainty: both ends within 4 tol of the neighbouring chords' lines (each
# end's radius is known to tol; a line through two such points, extended by one chord, to about 3 tol)
STRAIGHT = 4.0
SHARE = 0.5  # a round adds at most this share of the budget left (rounded up): later rounds keep rays for the
# gaps still uncertain after it (a bend halved is found again; a gap that only looked uncertain is not)
UNCERTAIN = ("capped", "undecided", "solver_failed")  # statuses whose boundary is not bracketed


def check_refine(config) -> None:
    """Check ``refine``: an integer in ``0..REFINE_MAX``; when set, ``grid:K`` rays (K >= 3) only."""
    M = config.refine
    if not isinstance(M, (int, np.integer)) or isinstance(M, bool) or not 0 <= M <= REFINE_MAX:
        raise JobError(f"refine: got {M!r}, expected a number of extra rays in 0..{REFINE_MAX} (0: off)")
    if not M:
        return
    kind, _, count = str(config.rays).partition(":")
    if config.directions is not None or kind != "grid":
        what = "a directions file" if config.directions is not None else f"rays {config.rays!r}"
        raise JobError(f"refine: got {M} with {what}, expected grid:K rays (refinement splits angles of the "
                       "output plane)")
    if count.strip().isdigit() and int(count) < 3:
        raise JobError(f"refine: got {M} with {config.rays!r}, expected at least grid:3 (a polygon)")


def _corner_areas(p: np.ndarray) -> np.ndarray:
    """Return per gap ``(g, g+1)`` of the closed polygon ``p`` (angle order) its corner triangle, or 0."""
    n = len(p)
    if n < 4:
        return np.zeros(n)
    a, b = p, np.roll(p, -1, axis=0)
    u, v = a - np.roll(p, 1, axis=0), b - np.roll(p, -2, axis=0)  # the chords before a and after b, forward
    cross = lambda x, y: x[:, 0] * y[:, 1] - x[:, 1] * y[:, 0]  # noqa: E731
    det = cross(v, u)  # a + s u = b + t v
    w = b - a
    with np.errstate(invalid="ignore", divide="ignore"):
        s, t = cross(v, w) / det, cross(u, w) / det
        q = a + s[:, None] * u
        side = np.sign(cross(a, b))
        inside = (np.sign(cross(a, q)) == side) & (np.sign(cross(q, b)) == side)
        ok = (np.abs(det) > 1e-12 * np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)) & (s >= 0) \
            & (t >= 0) & inside
        tri = 0.5 * np.abs(cross(q - a, w))
    return np.where(ok & np.isfinite(tri), tri, 0.0)


def _straight(p: np.ndarray, tol: float) -> np.ndarray:
    """Return per gap ``(g, g+1)`` whether the boundary is one straight edge there (to the rays' resolution).

    Both ends lie, within ``STRAIGHT tol`` of their radius, on the lines of the chords beside the gap.
    """
    if len(p) < 4:
        return np.zeros(len(p), bool)
    a, b = p, np.roll(p, -1, axis=0)
    before, after = np.roll(p, 1, axis=0), np.roll(p, -2, axis=0)

    def off(x, y, z):  # distance of z from the line through x and y, over |z|
        d = y - x
        n = np.linalg.norm(d, axis=1)
        cross = d[:, 0] * (z - x)[:, 1] - d[:, 1] * (z - x)[:, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.abs(cross) / (n * np.linalg.norm(z, axis=1))

    with np.errstate(invalid="ignore"):
        return (off(before, a, b) <= STRAIGHT * tol) & (off(after, b, a) <= STRAIGHT * tol)


def _shoelace(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def gap_ranks(rows, pos: np.ndarray, outputs, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rank the gaps between angular neighbours of the rays at positions ``pos`` (units of 2π/K, by index).

    ``rows``: a DataFrame of every (fault, controller, ray) of those rays (``status``, ``y_i``, ``y_j``).
    Returns ``order`` (ray indices in angle order; gap ``g`` runs from ``order[g]`` to ``order[g+1]``,
    cyclically), and per gap its tier and score, the largest ``(tier, score)`` over the loops: tier 3
    statuses differ, 2 a status in :data:`UNCERTAIN`, 1 a bend (score: triangle over ``tol`` area), 0 a
    jump only (score: jump over :data:`JUMP`), -1 certain.
    """
    order = np.argsort(pos, kind="stable")
    n = len(order)
    tier, score = np.full(n, -1), np.zeros(n)
    cols = [f"y_{outputs[0]}", f"y_{outputs[1]}"]
    for _, part in rows.groupby(["fault", "controller"], sort=False):
        part = part.set_index(part.ray.astype(np.int64)).reindex(order)
        st = part.status.to_numpy(object)
        p = part[cols].to_numpy(float)
        unc = np.isin(st, UNCERTAIN)
        rho = np.hypot(p[:, 0], p[:, 1])
        rho_b = np.roll(rho, -1)
        big = np.maximum(rho, rho_b)
        with np.errstate(invalid="ignore", divide="ignore"):
            jump = np.nan_to_num(np.where(big > 0, np.abs(rho - rho_b) / big, 0.0) / JUMP)
        jump = np.where(_straight(p, tol), 0.0, jump)  # a straight edge seen obliquely: its radii jump
        area = _shoelace(p) if np.all(np.isfinite(p)) else 0.0
        bend = np.nan_to_num(_corner_areas(p) / (tol * area)) if area > 0 else np.zeros(n)
        t = np.select([st != np.roll(st, -1), unc | np.roll(unc, -1), bend > 1, jump > 1], [3, 2, 1, 0], -1)
        sc = np.select([t >= 2, t == 1, t == 0], [np.maximum(bend, jump), bend, jump], 0.0)
        better = (t > tier) | ((t == tier) & (sc > score))
        tier, score = np.where(better, t, tier), np.where(better, sc, score)
    return order, tier, score


def plan_round(rows, pos: np.ndarray, K: int, outputs, tol: float, budget: int) -> tuple[list[float], str]:
    """Return the next round's mid-angles (units of 2π/K, sorted; at most ``budget``) and why it ends there.

    The reason is ``"budget"`` when uncertain gaps were left out, else empty, or (no angle) why none is left.
    """
    order, tier, score = gap_ranks(rows, pos, outputs, tol)
    start = pos[order]
    width = np.roll(start, -1) - start
    width[-1] += K  # the last gap wraps around
    uncertain = tier >= 0
    splittable = width >= 2.0 ** (1 - MAX_LEVEL)
    cand = np.flatnonzero(uncertain & splittable)
    if not len(cand):
        return [], ("gaps uncertain only at the minimum spacing" if uncertain.any()
                    else "no uncertain gap left")
    rank = np.lexsort((start[cand], -score[cand], -tier[cand]))
    take = cand[rank[:math.ceil(SHARE * budget)]]
    mids = sorted(float((start[g] + width[g] / 2) % K) for g in take)
    return mids, "" if len(take) == len(cand) else "budget"


class Refiner:
    """The rounds of one refined estimate: its growing ray source, each ray's round, the plan of the next."""

    def __init__(self, est, note):
        self.est, self.note = est, note
        self.K = est.rays.count
        self.budget = est.config.refine
        self.ends = [self.K]  # ray index after each round's last ray (round 0: the base rays)

    @property
    def positions(self) -> np.ndarray:
        """Angles of the rays so far in units of the base spacing, by ray index."""
        return np.concatenate([np.arange(self.K, dtype=float), np.asarray(self.est.rays.refined, float)])

    def round_of(self, ray: int) -> int:
        """Return the round that added ray ``ray`` (0: a base ray)."""
        return next(r for r, end in enumerate(self.ends) if ray < end)

    def tag(self, row: dict) -> dict:
        """``row`` with its ``refine_round``."""
        row["refine_round"] = self.round_of(int(row["ray"]))
        return row

    def current(self, rows):
        """Return the stored rows of the rays planned so far, their angles checked against the plan."""
        if not len(rows):
            return rows
        rows = rows[rows.ray < self.est.rays.count]
        refined = rows[rows.ray >= self.K]
        if len(refined):
            want = 2 * np.pi * self.positions[refined.ray.to_numpy(np.int64)] / self.K
            got = refined.theta.to_numpy(float)
            if not np.array_equal(got, want):
                i = int(np.argmax(got != want))
                raise ResultsError(f"stored refined ray {int(refined.ray.iloc[i])} has angle {got[i]!r}, the "
                                   f"plan {want[i]!r}: rows of another refinement; remove the output's part "
                                   "files to start again")
        return rows

    def advance(self, rows) -> bool:
        """Plan the next round from ``rows`` (every row of the rays so far); False when refinement ends."""
        left = self.budget - (self.est.rays.count - self.K)
        cfg = self.est.config
        if left > 0:
            mids, why = plan_round(rows, self.positions, self.K, cfg.outputs, cfg.tol, left)
        else:
            mids, why = [], "budget"
        r = len(self.ends)
        if not mids:
            used = self.est.rays.count - self.K
            reason = f"the budget of {self.budget} rays is used" if why == "budget" else why
            self.note(f"refinement: {used} rays added in {r - 1} rounds; stopped: {reason}")
            return False
        src = self.est.rays
        new = dataclasses.replace(src, count=src.count + len(mids), refined=(*src.refined, *mids))
        self.est = dataclasses.replace(self.est, rays=new)
        self.ends.append(new.count)
        deg = ", ".join(f"{360 * m / self.K:.4g}" for m in mids)
        self.note(f"refinement round {r}: {len(mids)} ray{'s' if len(mids) > 1 else ''} at θ = {deg} deg")
        return True


def refine_columns() -> dict:
    """Return the column a refined estimate's rows carry after the belief columns."""
    import pyarrow as pa

    return {"refine_round": pa.int32()}

