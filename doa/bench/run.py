"""Benchmarks: step times, piqp and cvxpy baselines, wall times, throughput, memory and the speed targets.

``doa bench`` or ``python -m doa.bench``: MPC step times, the straightforward piqp and cvxpy steps on the
same states, estimate wall times with 1 and 2 workers, throughput, peak memory and the rows of the speed
targets (:mod:`doa.bench.targets`).

Step times are measured on the states an estimate really visits: the bisection of a few rays is run once
step by step and its states recorded; then each method solves that sequence in order (the active-set
cache sees what it would see in an estimate), one ``perf_counter_ns`` per step.  Wall times run the CLI in
a fresh process (imports and worker start-up included).  No thresholds are asserted: the figures are
printed (``--json``: one JSON object, keys in the README's "Benchmarks" section).
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from doa.bench.targets import (
    format_targets,
    fused_step,
    plain_vs_process,
    runs_per_ray,
    sweep_extrapolation,
    targets,
)
from doa.bench.walls import first_ray, wall_benchmarks
from doa.bench.zoo import BOX6, format_zoo, qp_replay_rows, zoo
from doa.controllers import controller_names, make_controller
from doa.estimator.bisection import search_ray
from doa.estimator.rays import make_rays
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant

REPO = Path(__file__).resolve().parents[2]
PLANTS = ("mimo2x5", "admire")  # constant-B plants: the estimator (and so its states) needs one


class _Enough(BaseException):
    """Raised by the recorder once it holds ``limit`` states: the rest of the search is not needed.

    A BaseException, so that no ``except Exception`` of the loop or the search takes it for a failed step.
    """


class _Recorder:
    """Stands in for a controller and records the states it is asked about (at most ``limit``)."""

    def __init__(self, ctl, states: list, limit: int = 2**62):
        self.ctl, self.states, self.limit = ctl, states, limit

    def step(self, x, u_prev=None, ref=None):
        if len(self.states) >= self.limit:
            raise _Enough
        self.states.append(np.array(x, dtype=float))
        return self.ctl.step(x, u_prev, ref)


def estimate_states(loop: ClosedLoop, rays: np.ndarray, limit: int) -> np.ndarray:
    """Return the states (in order) where the bisection of ``rays`` asks the controller, at most ``limit``."""
    states: list = []
    ctl, fused = loop.ctl, loop.fused
    loop.ctl, loop.fused = _Recorder(ctl, states, limit), None
    try:
        for d in rays:
            search_ray(loop, d)
    except _Enough:  # the first ``limit`` states are those of the full search: deterministic, in order
        pass
    finally:
        loop.ctl, loop.fused = ctl, fused
    return np.array(states[:limit])


def _time_steps(fn, states: np.ndarray) -> np.ndarray:
    """Per-call wall time (µs) of ``fn(x)`` over ``states`` in order."""
    out = np.empty(len(states))
    clock = time.perf_counter_ns
    for i, x in enumerate(states):
        t0 = clock()
        fn(x)
        out[i] = clock() - t0
    return out / 1e3


def _summary(us: np.ndarray) -> dict:
    return {"n": int(us.size), "median_us": round(float(np.median(us)), 2),
            "p95_us": round(float(np.percentile(us, 95)), 2)}


def _cvxpy_step(ctl):
    """Build a cvxpy Parameter-based formulation of ``ctl``'s condensed QP; None when cvxpy is missing."""
    try:
        import cvxpy as cp
    except ImportError:
        return None, "cvxpy not installed"
    qp = ctl.qp
    G, lo, hi = qp.constraint_rows()
    z = cp.Variable(qp.P.shape[0])
    c = cp.Parameter(qp.P.shape[0])
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(qp.P)) + c @ z),
                      [G @ z <= hi, G @ z >= lo])
    solver = "PIQP" if "PIQP" in cp.installed_solvers() else "CLARABEL"

    def step(x):
        c.value = qp.Lx @ x + qp.c0
        prob.solve(solver=solver, warm_start=True)
        return ctl.E @ z.value + ctl.e0

    return step, solver


def step_benchmarks(n_states: int, n_rays: int, cvxpy_states: int, plants=PLANTS) -> dict:
    """Per-step times of every controller and of the piqp/cvxpy baselines on estimate states."""
    rows, ratios = [], []
    for name in plants:
        plant = load_plant(name)
        fault = "stuck" if "stuck" in plant.faults else next(iter(plant.faults))
        rays = make_rays(f"grid:{max(n_rays, 2)}", plant.C, 0, (0, 1), None).D
        fca_states = None
        for c in sorted(controller_names(), key=lambda c: c != "fca"):
            try:
                loop = ClosedLoop(plant, fault, c)
                states = estimate_states(loop, rays, n_states)
                fresh = ClosedLoop(plant, fault, c).ctl  # an empty cache, as a worker starts
            except Exception as exc:  # noqa: BLE001  (no estimate for it: time it on fca's states)
                try:
                    fresh = make_controller(c, plant, plant.fault(fault))
                except Exception as exc2:  # noqa: BLE001  (a comparator may not apply to this plant)
                    rows.append({"plant": name, "fault": fault, "controller": c, "method": "step",
                                 "error": f"{type(exc2).__name__}: {exc2}"})
                    continue
                if fca_states is None:
                    rows.append({"plant": name, "fault": fault, "controller": c, "method": "step",
                                 "error": f"{type(exc).__name__}: {exc}"})
                    continue
                t = _time_steps(fresh.step, fca_states)
                rows.append({"plant": name, "fault": fault, "controller": c, "method": "step (fca states)",
                             **_summary(t)})
                continue
            if c == "fca":
                fca_states = states
            t_step = _time_steps(fresh.step, states)
            rows.append({"plant": name, "fault": fault, "controller": c, "method": "step",
                         **_summary(t_step)})
            qp = getattr(ctl := loop.ctl, "qp", None)
            if qp is None or not hasattr(qp, "solve_direct"):
                continue

            def piqp_step(x, ctl=ctl, qp=qp):
                z, _ = qp.solve_direct(x)
                return ctl.E @ z + ctl.e0

            t_piqp = _time_steps(piqp_step, states)
            rows.append({"plant": name, "fault": fault, "controller": c, "method": "piqp",
                         **_summary(t_piqp)})
            ratio = {"plant": name, "controller": c,
                     "piqp_over_step": round(float(np.median(t_piqp) / np.median(t_step)), 1)}
            if cvxpy_states:
                cstep, solver = _cvxpy_step(ctl)
                if cstep is None:
                    rows.append({"plant": name, "fault": fault, "controller": c, "method": "cvxpy",
                                 "error": solver})
                else:
                    sub = states[:: max(1, len(states) // cvxpy_states)][:cvxpy_states]
                    cstep(sub[0])  # the first solve compiles the problem
                    t_cvx = _time_steps(cstep, sub)
                    rows.append({"plant": name, "fault": fault, "controller": c, "method": f"cvxpy-{solver}",
                                 **_summary(t_cvx)})
                    ratio["cvxpy_over_step"] = round(float(np.median(t_cvx) / np.median(t_step)), 1)
            ratios.append(ratio)
    return {"steps": rows, "ratios": ratios}


def throughput(plant_name: str = "mimo2x5", fault: str = "stuck", rays: str = "grid:32") -> list[dict]:
    """Count steps and piqp solves per second over a whole (single-process) estimate, per controller."""
    plant = load_plant(plant_name)
    D = make_rays(rays, plant.C, 0, (0, 1), None).D
    out = []
    for c in ("fca", "standard"):
        loop = ClosedLoop(plant, fault, c)
        t0 = time.perf_counter()
        steps = sum(search_ray(loop, d).n_steps for d in D)
        wall = time.perf_counter() - t0
        st = loop.ctl.qp.cache.stats()
        out.append({"plant": plant_name, "fault": fault, "rays": rays, "controller": c,
                    "wall_s": round(wall, 3), "steps": steps, "steps_per_s": round(steps / wall),
                    "us_per_step": round(wall / steps * 1e6, 2),
                    "piqp_solves": st["misses"], "piqp_solves_per_s": round(st["misses"] / wall, 1),
                    "cache": st})
    return out


def plain_loop(plant_name: str = "mimo2x5", fault: str = "stuck", rays: str = "grid:32", n_rays: int = 2,
               steps: int = 2000, tol: float = 1e-3) -> list[dict]:
    """Time the estimate the plain way, beside ours on the same rays: seconds per ray.

    Plain: piqp on every step (:meth:`CondensedMPC.solve_direct`), fixed-length simulations of ``steps``
    samples with no certificate (converged when ``|x_T| <= 1e-6 |x_0|``; a run stops early only when
    ``|x|`` passes 1e12), the same bisection from ``[0, r_ncr]`` (doubling where ``r_ncr`` is infinite).
    Ours: :func:`search_ray`.  ``n_rays`` rays spread over the grid; per-ray seconds extrapolate to the
    whole estimate (``x rays``).
    """
    plant = load_plant(plant_name)
    D = make_rays(rays, plant.C, 0, (0, 1), None).D
    pick = D[len(D) // 4:: max(1, len(D) // n_rays)][:n_rays]  # from θ = π/2 on: rays with a finite r_ncr
    out = []
    for c in ("fca", "standard"):
        loop = ClosedLoop(plant, fault, c)
        ctl, ps = loop.ctl, loop.plant_step

        def converges(x0, ctl=ctl, ps=ps):
            x = x0.copy()
            for _ in range(steps):
                z, st = ctl.qp.solve_direct(x)
                if st != "solved":
                    return False
                x = ps.next(x, ps.clip(ctl.E @ z + ctl.e0))
                if not np.linalg.norm(x) < 1e12:
                    return False
            return np.linalg.norm(x) <= 1e-6 * np.linalg.norm(x0)

        t0 = time.perf_counter()
        sims = 0
        plain_r = []
        for d in pick:
            r_lo, r_hi = 0.0, loop.ncr.radius(d)
            if not np.isfinite(r_hi):
                r = 1.0
                while r < 1e6 and converges(r * d):
                    r_lo, r, sims = r, 2 * r, sims + 1
                r_hi, sims = r, sims + 1
            for _ in range(60):  # a bracket that never closes (no run ever converged) stops here
                if r_hi - r_lo <= tol * r_hi:
                    break
                r = 0.5 * (r_lo + r_hi)
                sims += 1
                if converges(r * d):
                    r_lo = r
                else:
                    r_hi = r
            plain_r.append(r_lo)
        plain = (time.perf_counter() - t0) / len(pick)
        fresh = ClosedLoop(plant, fault, c)
        t0 = time.perf_counter()
        ours_r = [search_ray(fresh, d, tol=tol).r_lo for d in pick]
        ours = (time.perf_counter() - t0) / len(pick)
        out.append({"plant": plant_name, "fault": fault, "controller": c, "rays_timed": len(pick),
                    "steps_per_sim": steps, "plain_s_per_ray": round(plain, 3),
                    "ours_s_per_ray": round(ours, 4), "ratio": round(plain / ours, 1),
                    "max_rel_diff_r_lo": float(np.max(np.abs(np.subtract(plain_r, ours_r))
                                                      / np.maximum(ours_r, 1e-300))),
                    f"plain_s_extrapolated_{rays}": round(plain * len(D), 1),
                    f"ours_s_extrapolated_{rays}": round(ours * len(D), 2)})
    return out


def box6_vs_plain(short: bool = False) -> list[dict]:
    """Time the decoupled 6-mode plant: the plain loop (piqp every step) vs :func:`search_ray`, s per ray.

    box6 has two identical actuators per mode: duplicate allocator rows, many independent saturation patterns.
    """
    if not BOX6.exists():
        return [{"plant": "box6", "error": "tests/plants/box6.toml is in a source checkout only"}]
    rows = (plain_loop(str(BOX6), "stuck", "sphere:16", n_rays=1, steps=200, tol=1e-2) if short
            else plain_loop(str(BOX6), "stuck", "sphere:16", n_rays=2, steps=2000, tol=1e-3))
    for r in rows:
        r["plant"] = "box6"
    return rows


def run_bench(short: bool = False, memory_rays: int | None = None, walls: bool = True) -> dict:
    """All benchmarks; ``short`` is the CI mode (fewer states, the smoke job, no large estimate)."""
    from doa.qp.backend import backend_versions

    t0 = time.perf_counter()
    n_states, n_rays, n_cvx = (300, 2, 30) if short else (5000, 8, 300)
    memory_rays = (0 if short else 1024) if memory_rays is None else memory_rays
    res = {"mode": "short" if short else "full",
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                       **backend_versions(), "platform": platform.platform(),
                       "load_avg": [round(v, 2) for v in os.getloadavg()]}}
    res.update(step_benchmarks(n_states, n_rays, n_cvx, PLANTS[:1] if short else PLANTS))
    res["throughput"] = throughput(rays="grid:4" if short else "grid:32")
    res["fused_step"] = fused_step(reps=2000 if short else 20000)
    res["plain_loop"] = plain_loop(n_rays=1, steps=400, tol=1e-2) if short else plain_loop()
    res["walls"] = wall_benchmarks(short, memory_rays, 1 if short else 5) if walls else []
    res["first_ray"] = first_ray(1 if short else 3)
    if walls:  # whole processes: the 42-ray comparison of the targets (smaller in short mode)
        res["plain_vs_process"] = (plain_vs_process(("stuck",), 2, 1e-2, 1, 200, 1, ("fca",)) if short
                                   else plain_vs_process())
    res["runs_per_ray"] = runs_per_ray(rays="sphere:8" if short else "sphere:128")
    res["sweep"] = (sweep_extrapolation((0.0,), 2, 64) if short else sweep_extrapolation())
    res["zoo"] = zoo("sphere:2", plants=("mimo2x5", "box6", "planar_robot")) if short else zoo()
    res["box6_vs_plain"] = box6_vs_plain(short)
    res["qp_replay"] = qp_replay_rows(rays="sphere:2") if short else qp_replay_rows()
    res["targets"] = targets(res)
    res["machine"]["load_avg_end"] = [round(v, 2) for v in os.getloadavg()]
    res["bench_wall_s"] = round(time.perf_counter() - t0, 1)
    return res


def format_table(res: dict) -> str:
    """Format the figures as Markdown tables (the README's Benchmarks section), the targets first."""
    lines = format_targets(res["targets"]) + [""] if res.get("targets") else []
    lines += ["| plant | controller | method | n | median µs | p95 µs |", "|---|---|---|---|---|---|"]
    for r in res["steps"]:
        if "error" in r:
            lines.append(f"| {r['plant']} | {r['controller']} | {r['method']} | – | {r['error']} | |")
        else:
            lines.append(f"| {r['plant']} | {r['controller']} | {r['method']} | {r['n']} | "
                         f"{r['median_us']} | {r['p95_us']} |")
    lines += ["", "| plant | controller | piqp / step | cvxpy / step |", "|---|---|---|---|"]
    for r in res["ratios"]:
        lines.append(f"| {r['plant']} | {r['controller']} | {r['piqp_over_step']}× | "
                     f"{str(r['cvxpy_over_step']) + '×' if 'cvxpy_over_step' in r else '–'} |")
    lines += ["", "| estimate (one process) | controller | steps | steps/s | µs/step | piqp solves | "
              "piqp/s |", "|---|---|---|---|---|---|---|"]
    for r in res["throughput"]:
        lines.append(f"| {r['plant']} {r['fault']} {r['rays']} | {r['controller']} | {r['steps']} | "
                     f"{r['steps_per_s']} | {r['us_per_step']} | {r['piqp_solves']} | "
                     f"{r['piqp_solves_per_s']} |")
    if res.get("plain_loop"):
        lines += ["", "| plain loop vs ours | controller | plain s/ray | ours s/ray | ratio |",
                  "|---|---|---|---|---|"]
        for r in res["plain_loop"]:
            lines.append(f"| {r['plant']} {r['fault']} ({r['rays_timed']} rays, {r['steps_per_sim']} "
                         f"steps/sim) | {r['controller']} | {r['plain_s_per_ray']} | {r['ours_s_per_ray']} | "
                         f"{r['ratio']}× |")
    if res["walls"]:
        lines += ["", "| run | --jobs 1 s | --jobs 2 s | speed-up | estimate phase s (1 / 2) | "
                  "phase speed-up | bound | peak RSS MB (tree, jobs 2) | peak PSS MB (tree, jobs 2) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in res["walls"]:
            j1, j2 = r.get("jobs1", {}), r["jobs2"]
            lines.append(f"| {r['what']} | {j1.get('wall_s', '–')} | {j2['wall_s']} | "
                         f"{r.get('speedup_2_over_1', '–')} | {j1.get('estimate_phase_s', '–')} / "
                         f"{j2.get('estimate_phase_s', '–')} | {r.get('phase_speedup_2_over_1', '–')} | "
                         f"{r.get('amdahl_bound_2', '–')} | {j2['peak_rss_mb']} | "
                         f"{j2.get('peak_pss_mb', '–')} |")
    lines += format_zoo(res)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """``python -m doa.bench [--short] [--json] [--memory-rays K] [--no-walls]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m doa.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--short", action="store_true",
                    help="CI mode: fewer states, the smoke job, no 1024-ray run")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--memory-rays", type=int, default=None,
                    help="rays of the peak-memory estimate (0: skip)")
    ap.add_argument("--no-walls", action="store_true", help="skip the estimate wall-time runs")
    a = ap.parse_args(argv)
    res = run_bench(a.short, a.memory_rays, not a.no_walls)
    print(json.dumps(res, indent=1) if a.json else format_table(res))


if __name__ == "__main__":
    main()
