"""Margin probes and the bisection: a value of the scalar in, a verdict out; the first change bisected.

A *probe* turns a value of the scalar into a verdict: certified runs of the estimator's closed loop
(:class:`doa.loop.closedloop.ClosedLoop`: ``converged`` by the terminal certificate, ``diverged`` by the NCR
certificate, else ``undecided``) for a fixed fault, or a simulated scenario classified segment by segment
(:func:`doa.simulation.scenarios.classify`: ``stable``, ``bounded``, ``unstable``; a run holds when every
chosen segment is in the scan's ``accept`` classes).  :func:`find_flip` walks from the paper's point towards
the end of the range where the verdict changes and bisects the first change.  The x0 scale of a fixed fault is
a domain of attraction along one ray: it is read from :func:`doa.estimator.batch.estimate` (``r_lo / |x0|``,
bracket ``[r_lo, r_hi] / |x0|``) and, with ``rays``, along other directions of the same length.

Choices (the issue is silent):

* ``largest`` seeks the largest holding value (it holds below, fails above); ``smallest`` the mirror;
  the threshold is the holding end of the final bracket, the bracket ``[lo, hi]`` is at most
  ``tol × (range width)`` wide (the estimator's relative ``tol`` for the x0 scale of a fixed fault).
* ``fragile``: the verdict at the paper's point ``p`` differs at ``p/2`` or ``2p`` (clipped to the range),
  or the bracket lies inside ``(p/2, 2p)``; undefined (null) when ``p = 0``.  Along the extra directions of
  an x0 scale it is read from the estimator's certified bracket (no verdict columns).
* ``undecided``, ``infeasible`` (the origin not admissible) and ``no_certificate`` verdicts count as not
  holding and are counted in ``n_undecided``.  With the job's ``fallback = "simulated"``, a controller the
  estimator refuses (no fixed admissible set, or no terminal set) is decided by a fixed-fault simulation of
  ``sim_duration_s`` classified as one segment (``decided_by`` says which decided each row).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from doa.core.errors import DoaError, FaultError
from doa.estimator.bisection import RETRY_BUDGET
from doa.estimator.worker import closed_loop
from doa.loop.closedloop import CONVERGED, UNDECIDED, ClosedLoop, estimable_controllers
from doa.margin.spec import Condition, MarginJob, Scan
from doa.margin.table import row_template
from doa.plant.faultparams import apply_fault_params

HOLD_RANK = {"stable": 0, "bounded": 1}  # anything else (unstable, not reached, failed, infeasible) ranks 2
DEFAULT_FALLBACK_RANGE = 16.0  # a simulated x0 scale without a range searches [p/16, 16 p]
NO_BELIEF = {"believed": None, "detection_delay": 0, "rates": False}  # a fixed fault, known at once


@dataclass(frozen=True)
class Flip:
    """Where a verdict changes: threshold (the holding end), bracket, status and every verdict seen."""

    threshold: float
    lo: float
    hi: float
    status: str
    verdicts: dict
    fail_verdict: str | None = None  # the verdict at the failing end of the bracket


def find_flip(probe: Callable[[float], str], holds: Callable[[str], bool], seek: str, a: float, b: float,
              point: float, tol: float, grid: int = 0) -> Flip:
    """Bisect the first change of verdict from ``point`` within ``[a, b]``.

    ``seek = "largest"``: the scalar holds below the threshold (safe end ``a``); ``"smallest"``: above (safe
    end ``b``).  From ``point`` the walk goes to the unsafe end if the verdict holds there, else to the safe
    end, through ``grid`` equispaced values (none: straight to the end); the first value whose verdict
    differs from the point's is bisected against the one before it to ``tol × (b - a)``.

    Returns a :class:`Flip` with status ``ok``, ``beyond_range`` (holds up to the unsafe end: the threshold
    is that end, a bound) or ``fails_everywhere`` (no holding value found: threshold NaN).
    """
    seen: dict[float, str] = {}

    def test(v: float) -> bool:
        if v not in seen:
            seen[v] = probe(v)
        return holds(seen[v])

    at_point = test(point)
    safe, unsafe = (a, b) if seek == "largest" else (b, a)
    end = unsafe if at_point else safe
    walk = [float(v) for v in np.linspace(point, end, grid + 2)[1:]] if grid else [end]
    prev = point
    for v in walk:
        if test(v) != at_point:
            break
        prev = v
    else:
        if at_point:
            inf = np.inf if seek == "largest" else -np.inf
            return Flip(end, *sorted((end, inf)), "beyond_range", seen)
        return Flip(np.nan, a, b, "fails_everywhere", seen, seen[point])
    good, bad = (prev, v) if at_point else (v, prev)
    while abs(bad - good) > tol * (b - a):
        mid = 0.5 * (good + bad)
        if test(mid):
            good = mid
        else:
            bad = mid
    return Flip(good, min(good, bad), max(good, bad), "ok", seen, seen[bad])


def factor2(scan: Scan, probe: Callable[[float], str], holds: Callable[[str], bool], lo: float, hi: float,
            status: str) -> dict:
    """Verdicts at the paper's point, at half and at double it (clipped to the range) and ``fragile``."""
    p = scan.point
    if p == 0:
        return {"verdict_point": probe(p), "verdict_half": None, "verdict_double": None, "fragile": None}
    half, double = p / 2, 2 * p
    if scan.range is not None:
        half, double = (float(np.clip(v, *scan.range)) for v in (half, double))
    vp, vh, vd = probe(p), probe(half), probe(double)
    n_lo, n_hi = sorted((half, double))
    inside = status == "ok" and n_lo < lo and hi < n_hi
    fragile = holds(vh) != holds(vp) or holds(vd) != holds(vp) or inside
    return {"verdict_point": vp, "verdict_half": vh, "verdict_double": vd, "fragile": bool(fragile)}


# ------------------------------------------------------------------------------------------ probes


def refusal(controller: str) -> str:
    """Name why the estimator refuses: ``not_estimable`` (the controller) or ``no_certificate`` (the case)."""
    return "not_estimable" if controller not in estimable_controllers() else "no_certificate"


def fixed_fault_class(plant, fault: str, controller: str, x0: np.ndarray, duration_s: float) -> str:
    """Classify a fixed-fault run from ``x0`` (one segment of ``duration_s``, static actuators)."""
    from doa.simulation.scenarios import Method, Scenario, Segment, run_scenario, segment_rows

    seg = Segment("whole run", 0.0, duration_s)
    sc = Scenario("fixed-fault", plant, np.asarray(x0, float), duration_s,
                  (Method(controller, controller, controller, fault),), segments=(seg,), enforce_rates=False)
    return str(segment_rows(run_scenario(sc), sc, seg)[0]["stability"])


class CertifiedProbe:
    """Certified runs from x0 under a fixed condition, one scalar varied (x0 scale or a fault parameter)."""

    def __init__(self, job: MarginJob, scan: Scan, cond: Condition, controller: str, plant=None):
        self.job, self.scan, self.cond, self.controller = job, scan, cond, controller
        self.deciders: set[str] = set()
        self.cache: dict[float, str] = {}
        self._loops: dict = {}
        self._plant = plant  # the job's plant under cond, when the caller has derived it (x0 scans)

    def _plant_and_x0(self, value: float):
        fp = dict(self.cond.fault_params)
        if self.scan.scalar == "x0_scale":
            x0 = value * self.job.x0
            if self._plant is not None:
                return self._plant, x0
        else:
            fp[self.scan.scalar] = self.scan.native(value)
            x0 = self.scan.x0_scale * self.job.x0
        return apply_fault_params(self.job.plant, fp, (self.cond.fault,)), x0

    def _loop(self, plant):
        key = plant.content_hash
        if key not in self._loops:
            try:  # through this process's loop cache: an x0 scan's loop is the estimate's
                self._loops[key] = closed_loop(plant, self.cond.fault, self.controller, {},
                                               self.job.max_steps, **NO_BELIEF)
            except FaultError:
                self._loops[key] = "infeasible"
            except DoaError as exc:
                self._loops[key] = (refusal(self.controller), str(exc))
        return self._loops[key]

    def __call__(self, value: float) -> str:
        """Return the verdict at ``value`` (cached)."""
        if value in self.cache:
            return self.cache[value]
        plant, x0 = self._plant_and_x0(value)
        loop = self._loop(plant)
        if isinstance(loop, ClosedLoop):
            out, _ = loop.run(x0)
            if out == UNDECIDED:
                out, _ = loop.run(x0, RETRY_BUDGET * loop.max_steps)
            self.deciders.add("certified")
        elif loop == "infeasible" or self.job.fallback != "simulated":
            out = loop if isinstance(loop, str) else loop[0]
        else:
            out = fixed_fault_class(plant, self.cond.fault, self.controller, x0, self.job.sim_duration_s)
            self.deciders.add("simulated")
        self.cache[value] = out
        return out

    def holds(self, verdict: str) -> bool:
        """Converged (certified) or stable (the simulated fallback)."""
        return verdict == CONVERGED or verdict == "stable"


class ScenarioProbe:
    """The scenario of ``scan`` for one method, the scalar applied; verdict: the worst segment class."""

    def __init__(self, scan: Scan, method: str):
        self.scan, self.method = scan, method
        self.deciders = {"simulated"}
        self.cache: dict[float, str] = {}

    def scenario(self, value: float):
        """Return the scenario with ``value`` applied, reduced to this method."""
        from doa.simulation.scenarios import Segment, reference_signal

        sc, scan = self.scan.scenario, self.scan
        sc = dataclasses.replace(sc, methods=tuple(m for m in sc.methods if m.key == self.method),
                                 segments=sc.segments or (Segment("whole run", 0.0, sc.duration_s),))
        v = scan.native(value)
        if scan.scalar == "x0_scale":
            return dataclasses.replace(sc, x0=v * sc.x0)
        if scan.scalar == "event_time":
            events = list(sc.events)
            events[scan.event] = dataclasses.replace(events[scan.event], t=sc.sample(v))
            return dataclasses.replace(sc, events=tuple(events))
        if scan.scalar in ("stuck_position", "limit_scale"):
            plant = apply_fault_params(sc.plant, {scan.scalar: v}, (scan.fault,))
            return dataclasses.replace(sc, plant=plant)
        ref = {**sc.reference, ("period_s" if scan.scalar == "ref_period" else "radius"): v}
        reference_signal(ref, sc.plant, 1)
        return dataclasses.replace(sc, reference=ref)

    def __call__(self, value: float) -> str:
        """Return the worst class over the judged segments at ``value`` (cached)."""
        from doa.simulation.scenarios import run_scenario, segment_rows

        if value in self.cache:
            return self.cache[value]
        sc = self.scenario(value)
        try:
            df = run_scenario(sc)
        except FaultError:
            self.cache[value] = "infeasible"
            return "infeasible"
        classes = [r["stability"] for g in sc.segments if g.name in self.scan.segments
                   for r in segment_rows(df, sc, g)]
        worst = max(classes, key=lambda c: HOLD_RANK.get(c, 2))
        self.cache[value] = worst
        return worst

    def holds(self, verdict: str) -> bool:
        """Tell whether the verdict is one of the scan's accepted classes."""
        return verdict in self.scan.accept


# ------------------------------------------------------------------------------------------ rows


def bisect_row(job: MarginJob, scan: Scan, key, seek: str) -> dict:
    """Compute one margin row by :func:`find_flip` (``key``: (condition, controller) or a scenario method)."""
    t0 = time.perf_counter()
    if scan.certified:
        cond, ctl = key
        probe = CertifiedProbe(job, scan, cond, ctl)
        row = row_template(scan, job.plant.name, cond.label, ctl, ctl, seek)
    else:
        probe = ScenarioProbe(scan, key)
        ctl = next(m.controller for m in scan.scenario.methods if m.key == key)
        row = row_template(scan, scan.scenario.plant.name, ", ".join(scan.segments), key, ctl, seek)
    a, b = scan.range or (scan.point / DEFAULT_FALLBACK_RANGE, scan.point * DEFAULT_FALLBACK_RANGE)
    if isinstance(probe, CertifiedProbe):
        plant, _ = probe._plant_and_x0(scan.point)
        loop = probe._loop(plant)
        if isinstance(loop, tuple) and loop[0] == "not_estimable" and job.fallback != "simulated":
            return {**row, "status": "not_estimable", "note": loop[1], "decided_by": "certified",
                    "wall_s": time.perf_counter() - t0}
    flip = find_flip(probe, probe.holds, seek, a, b, scan.point, scan.tol, scan.grid)
    row.update(threshold=flip.threshold, lo=flip.lo, hi=flip.hi, status=flip.status,
               verdict_fail=flip.fail_verdict)
    row.update(factor2(scan, probe, probe.holds, flip.lo, flip.hi, flip.status))
    verdicts = probe.cache
    row.update(n_evals=len(verdicts), n_undecided=sum(not _decisive(v) for v in verdicts.values()),
               decided_by="+".join(sorted(probe.deciders)) or "certified", wall_s=time.perf_counter() - t0)
    return row


def _decisive(verdict: str) -> bool:
    return verdict in ("converged", "diverged", "stable", "bounded", "unstable")
