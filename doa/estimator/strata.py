"""``strata:K`` rays: the sphere stratified by the NCR's radius, a pilot, then Neyman allocation (theory §13).

The volume ``V = V_n E[r(d)^n]`` of a star-shaped domain is dominated, in 5 to 14 dimensions, by the few
directions where ``r`` is large; ``sphere:K`` spends its rays uniformly.  Every domain lies inside its NCR, so
``r(d) <= r_ncr(d)``, and ``r_ncr`` of a million directions is one matrix product.  The proxy is
``p(d) = max r_ncr(d)`` over the job's loops (every fault and controller: one ray set serves them all,
paired).

* **Strata**: ``H`` bands of ``log p`` (:func:`strata_count`) with design probabilities ``1/2, 1/4, ...,
  2^-(H-1), 2^-(H-1)`` (the top band last), thresholds at those quantiles of a pool of :data:`THRESHOLD_POOL`
  directions; ``p = inf`` falls in the top band.
* **Weights**: ``w_h`` is the share of a second, independent pool of :data:`POOL` directions in band ``h``
  (unbiased given the thresholds; its error enters the interval, :mod:`doa.results.stratified`).
* **Pilot** (stage 1): ``K_p = max(4 H, K / 8)`` rays, equal per band, each band's rays the first directions
  of an independent stream that fall in it (exact conditional sampling by rejection, :data:`STREAM_CHUNK` at a
  time).
* **Stage 2**: the other ``K - K_p`` rays, at least the pilot's count per band, of the rest a share
  :data:`DEFENSIVE` in proportion to ``w_h`` (proportional allocation is never worse than plain sampling with
  as many rays: a defence against a pilot the proxy misleads) and the others in proportion to ``w_h S_h``
  (Neyman), ``S_h^2`` the sum over the job's volumes and paired ratios of the band's pilot variance of ``r^n``
  (or of ``r_f^n - Q r_s^n``) relative to the estimate; stage 2's directions come from a third stream.

Ray ids: the pilot's ``0 .. K_p - 1`` band after band, then stage 2's band after band.  Every direction is
reproducible from the seed (and stage 2's counts from the pilot's rows, themselves reproducible); the
estimate runs the pilot, allocates from its stored rows, then the rest (:func:`two_stage`), and a rerun
resumes either stage.  The rows are the same certified bisection as any other ray's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from doa.core.errors import JobError

POOL = 2**18  # directions of the pool that estimates the band probabilities
THRESHOLD_POOL = 2**14  # directions whose log p quantiles set the band thresholds
STREAM_CHUNK = 2**14  # directions drawn at a time from a stage's stream
STREAM_MAX = 2**23  # directions a stage's stream may draw before the band counts are refused
MAX_STRATA = 12
PILOT_SHARE = 8  # the pilot is K / PILOT_SHARE rays (at least 4 a band)
DEFENSIVE = 0.5  # share of the stage-2 rays given in proportion to w_h (never worse than plain sampling)
MIN_RAYS = 16  # strata:K needs K >= this (two bands of four pilot and four stage-2 rays)


def strata_count(K: int) -> int:
    """Bands of ``strata:K``: ``min(log2 K - 2, log2(2^22 / K) + 1, 12)``, at least 2.

    The top band holds ``2^-(H-1)`` of the directions: finer bands in the tail where the volume sits, while
    every band keeps at least four pilot rays and a stage's stream stays below ``2^22`` expected draws.
    """
    lg = int(math.floor(math.log2(K)))
    return int(max(2, min(lg - 2, int(math.floor(math.log2(2**22 / K))) + 1, MAX_STRATA)))


def pilot_counts(K: int, H: int) -> list[int]:
    """Pilot rays per band: ``max(4 H, K // 8)`` shared equally, the remainder to the top bands."""
    Kp = max(4 * H, K // PILOT_SHARE)
    base, extra = divmod(Kp, H)
    return [base + (1 if h >= H - extra else 0) for h in range(H)]


def ncr_radii(ncr, D: np.ndarray) -> np.ndarray:
    """``r_ncr`` of each row of ``D`` (the vectorised :meth:`doa.loop.ncr.NullControllableRegion.radius`)."""
    r = np.full(len(D), np.inf)
    blocks = [(ncr.W, ncr.lo, ncr.hi)] + ([ncr.radius_rows] if ncr.radius_rows is not None else [])
    for W, lo, hi in blocks:
        if W.shape[0] == 0:
            continue
        wd = D @ np.asarray(W).T
        with np.errstate(divide="ignore", invalid="ignore"):
            cand = np.where(wd > 0, hi, lo) / wd  # the same quotients as radius(): hi / wd or lo / wd
        cand[np.abs(wd) <= 1e-12] = np.inf
        r = np.minimum(r, cand.min(axis=1))
    return r


def _directions(seed: int, stream: int, chunk: int, n: int, size: int = STREAM_CHUNK) -> np.ndarray:
    """Chunk ``chunk`` of uniform unit directions of stream ``stream`` (0, 1: the pools; 2, 3: the stages)."""
    D = np.random.default_rng([seed, stream, chunk]).standard_normal((size, n))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


@dataclass(eq=False)
class Design:
    """The bands of a ``strata:K`` ray set and its counts (what the summary needs, stored as metadata)."""

    K: int
    thresholds: list  # H - 1 increasing thresholds of log p
    pool_counts: list  # directions of the weight pool in each band
    pilot: list  # pilot rays per band
    extra: list | None = None  # stage-2 rays per band (None before the allocation)
    ncrs: tuple = ()
    seed: int = 0
    n: int = 0
    _cache: dict = field(default_factory=dict, repr=False)
    pool: int = POOL

    def __getstate__(self):  # workers get directions with their tasks: no cached arrays
        return {**self.__dict__, "_cache": {}}

    @property
    def H(self) -> int:
        """Number of bands."""
        return len(self.pilot)

    @property
    def count(self) -> int:
        """Rays of the current stage: the pilot's before the allocation, all ``K`` after."""
        return sum(self.pilot) + (sum(self.extra) if self.extra is not None else 0)

    def record(self) -> dict:
        """Return the JSON metadata ``doa.ray_strata`` (:func:`doa.results.stratified.design_from_meta`)."""
        return {"K": self.K, "thresholds": [float(t) for t in self.thresholds], "pool": self.pool,
                "pool_counts": [int(c) for c in self.pool_counts], "pilot": [int(c) for c in self.pilot],
                "extra": [int(c) for c in self.extra] if self.extra is not None else None}

    def proxy(self, D: np.ndarray) -> np.ndarray:
        """``p(d) = max r_ncr(d)`` over the job's loops (inf where no NCR bounds the ray)."""
        if not self.ncrs:
            return np.full(len(D), np.inf)
        return np.max([ncr_radii(ncr, D) for ncr in self.ncrs], axis=0)

    def band(self, D: np.ndarray) -> np.ndarray:
        """Band of each row of ``D`` (``log p`` against the thresholds; ``p = inf``: the top band)."""
        with np.errstate(divide="ignore"):
            return np.searchsorted(np.asarray(self.thresholds, float), np.log(self.proxy(D)), side="right")

    def stage_directions(self, stage: int) -> np.ndarray:
        """Return the directions of stage 1 (pilot) or 2, band after band (cached)."""
        if stage in self._cache:
            return self._cache[stage]
        need = np.asarray(self.pilot if stage == 1 else self.extra, dtype=np.int64)
        got: list[list[np.ndarray]] = [[] for _ in need]
        have = np.zeros(len(need), dtype=np.int64)
        for chunk in range(STREAM_MAX // STREAM_CHUNK):
            if (have >= need).all():
                break
            D = _directions(self.seed, 1 + stage, chunk, self.n)
            h = self.band(D)
            for j in np.flatnonzero(have < need):
                hits = D[h == j][: need[j] - have[j]]
                got[j].append(hits)
                have[j] += len(hits)
        else:
            raise JobError(f"strata:{self.K}: {STREAM_MAX} directions drew {have.tolist()} of the "
                           f"{need.tolist()} rays per band; use fewer rays")
        out = np.concatenate([np.concatenate(g) if g else np.zeros((0, self.n)) for g in got])
        self._cache[stage] = out
        return out


def design(K: int, n: int, seed: int, ncrs, pool: int = POOL) -> Design:
    """Return the bands of ``strata:K`` for the loops' NCRs ``ncrs``: thresholds, pool counts, pilot counts.

    ``pool``: directions of the weight pool (a multiple of :data:`STREAM_CHUNK`; tests take fewer).
    """
    H = strata_count(K)
    d = Design(K, [], [0] * H, pilot_counts(K, H), ncrs=tuple(ncrs), seed=seed, n=n)
    with np.errstate(divide="ignore"):
        lp = np.log(d.proxy(_directions(seed, 0, 0, n, THRESHOLD_POOL)))
    q = 1 - 0.5 ** np.arange(1, H)  # the tops of the bands 0 .. H-2
    d.thresholds = [float(t) for t in np.quantile(lp, q)] if np.isfinite(lp).any() else [np.inf] * (H - 1)
    counts = np.zeros(H, dtype=np.int64)
    for chunk in range(max(1, pool // STREAM_CHUNK)):
        counts += np.bincount(d.band(_directions(seed, 1, chunk, n)), minlength=H)
    d.pool_counts = counts.tolist()
    d.pool = int(counts.sum())
    return d


def bind(src, ncrs):
    """Return the ``strata`` :class:`~doa.estimator.rays.RaySource` with its bands from the loops' NCRs."""
    if src.design is not None:
        return src
    return replace(src, design=design(src.count, src.n, src.seed, ncrs))


def chunks(src, size: int):
    """``(first ray index, D, theta)`` of the current stage's rays (pilot first)."""
    d = src.design
    if d is None:
        raise JobError(f"{src.spec}: rays not bound to the plant's NCR (doa.estimator.strata.bind)")
    parts = [d.stage_directions(1)] + ([d.stage_directions(2)] if d.extra is not None else [])
    D = np.concatenate(parts)
    for start in range(0, len(D), size):
        part = D[start:start + size]
        yield start, part, np.full(len(part), np.nan)


def allocate(d: Design, rows, n: int) -> Design:
    """Stage 2's rays per band from the pilot's rows (Neyman on the job's volumes and paired ratios)."""
    from doa.results.stratified import neyman_scores

    S = neyman_scores(rows, d, n)
    w = np.asarray(d.pool_counts, float) / d.pool
    score = w * S
    left = d.K - 2 * sum(d.pilot)
    extra = np.asarray(d.pilot, dtype=np.int64).copy()
    if left > 0:
        share = score / score.sum() if score.sum() > 0 and np.isfinite(score).all() else w / w.sum()
        quota = left * (DEFENSIVE * w / w.sum() + (1 - DEFENSIVE) * share)
        add = np.floor(quota).astype(np.int64)
        rest = int(left - add.sum())
        add[np.argsort(-(quota - add), kind="stable")[:rest]] += 1
        extra += add
    return Design(d.K, d.thresholds, d.pool_counts, d.pilot, extra.tolist(), d.ncrs, d.seed, d.n, d._cache,
                  d.pool)


def _stored(out, config_hash: str):
    """Return the rows of a finished pilot (or of the whole estimate) in ``out`` with this hash, else None."""
    if not out.is_file():
        return None
    from doa.core.errors import DoaError
    from doa.results.schema import read_metadata, read_results

    try:
        if read_metadata(out).get("config_hash") != config_hash:
            return None
        return read_results(out)
    except DoaError:
        return None


def pending(src) -> bool:
    """Whether a bound ``strata`` source still needs its two stages run (not yet a pilot or a full stage)."""
    return src.kind == "strata" and src.design.extra is None and src.count == src.design.K


def two_stage(est, run):
    """Run the pilot of a ``strata`` estimate (``run``: the plain estimate), allocate, run the rest."""
    from doa.core.outputs import out_path

    d = est.rays.design
    pilot = replace(est, rays=replace(est.rays, design=d, count=sum(d.pilot)))
    out = out_path(est.config.out_path(est.plant.name))
    rows = _stored(out, est.config_hash)
    n_pilot = len(est.faults) * len(est.controllers) * sum(d.pilot)
    first = 0
    if rows is None or int((rows.ray < sum(d.pilot)).sum()) < n_pilot:
        rows = run(pilot)
        first = int(rows.attrs.get("computed", 0))
    full = allocate(d, rows[rows.ray < sum(d.pilot)], est.plant.n)
    result = run(replace(est, rays=replace(est.rays, design=full, count=full.count)))
    result.attrs["computed"] = first + int(result.attrs.get("computed", 0))
    return result
