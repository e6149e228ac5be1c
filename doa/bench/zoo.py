"""Bench rows across plants: the plant zoo, the decoupled 6-mode plant against the plain loop, recorded QPs.

* :func:`zoo` — one row per (plant, controller): µs per MPC step inside an estimate, closed-loop runs and
  steps per ray, the ray statuses and who answered the cache's misses, so that no plant is a surprise;
* :func:`qp_replay_rows` — the in-search QP (the active-set cache, misses by DAQP) against DAQP hot-started
  alone and piqp alone on the same recorded QPs (:mod:`doa.bench.qp_replay`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from doa.core.errors import DoaError
from doa.estimator.bisection import search_ray
from doa.estimator.rays import make_rays
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant

REPO = Path(__file__).resolve().parents[2]
BOX6 = REPO / "tests" / "plants" / "box6.toml"  # 6 decoupled anti-stable modes, 2 identical actuators each
ZOO = ("mimo2x5", "admire", "thrusters3", "box6", "planar_robot")


def _plant(name: str):
    """Load a zoo plant: a shipped one by name, ``box6`` from the test plants of a source checkout."""
    if name == "box6":
        if not BOX6.exists():
            raise DoaError("box6: tests/plants/box6.toml is in a source checkout only")
        return load_plant(BOX6)
    return load_plant(name)


def zoo(rays: str = "sphere:8", tol: float = 1e-3, plants=ZOO) -> list[dict]:
    """Search ``rays`` of each plant (its ``stuck`` fault, else its first) with a fresh loop per controller.

    A row per (plant, controller): ``us_per_step`` (search wall over MPC steps, the cache starting empty),
    ``cpu_us_per_step`` (the process's CPU time over the same steps: less sensitive than the wall to other
    processes on a shared machine, though it counts every thread of the process), ``runs_per_ray``,
    ``steps_per_ray``, ``s_per_ray``, ``statuses`` and ``solved_by`` (the backend that answered each cache
    miss); or ``error`` when the estimator refuses the plant (the planar robot's
    effectiveness depends on the position).
    """
    out = []
    for name in plants:
        try:
            plant = _plant(name)
        except DoaError as exc:
            out.append({"plant": name, "error": f"{type(exc).__name__}: {exc}"})
            continue
        fault = "stuck" if "stuck" in plant.faults else next(iter(plant.faults))
        D = make_rays(rays, plant.C, 0, (0, 1), None).D
        for c in ("fca", "standard"):
            row = {"plant": name, "fault": fault, "rays": rays, "tol": tol, "controller": c}
            try:
                loop = ClosedLoop(plant, fault, c)
            except DoaError as exc:
                out.append({**row, "error": f"{type(exc).__name__}: {str(exc).split(';')[0]}"})
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            res = [search_ray(loop, d, tol=tol) for d in D]
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            steps = sum(r.n_steps for r in res)
            statuses: dict[str, int] = {}
            for r in res:
                statuses[r.status] = statuses.get(r.status, 0) + 1
            qp = getattr(loop.ctl, "qp", None)
            out.append({**row, "us_per_step": round(wall / max(steps, 1) * 1e6, 1),
                        "cpu_us_per_step": round(cpu / max(steps, 1) * 1e6, 1),
                        "runs_per_ray": round(float(np.mean([r.n_sims for r in res])), 2),
                        "steps_per_ray": round(steps / len(D)), "s_per_ray": round(wall / len(D), 3),
                        "statuses": statuses, "solved_by": dict(getattr(qp, "solved_by", {}))})
    return out


def qp_replay_rows(plant_name: str = "mimo2x5", fault: str = "stuck", rays: str = "sphere:16",
                   tol: float = 1e-4) -> list[dict]:
    """Per controller: µs per recorded QP of the in-search cache (misses by DAQP), DAQP alone and piqp.

    ``cache_over_daqp``: the cache's µs per QP over DAQP's (hot-started from its previous solve, alone).
    """
    from doa.bench.qp_replay import record_qps, replay

    plant = load_plant(plant_name)
    out = []
    for c in ("fca", "standard"):
        X = record_qps(plant, fault, c, rays, tol)
        rows = {r["method"]: r for r in replay(plant, fault, c, X)}
        cache = rows["cache, miss by daqp, fresh"]
        daqp = rows["DAQP hot-started alone"]
        out.append({"plant": plant_name, "fault": fault, "rays": rays, "controller": c, "qps": len(X),
                    "cache_fresh_us": cache["us_per_qp"],
                    "cache_warm_us": rows["cache, miss by daqp, warm second pass"]["us_per_qp"],
                    "daqp_us": daqp["us_per_qp"], "piqp_us": rows["piqp alone (eps 1e-12)"]["us_per_qp"],
                    "cache_max_error": cache["max_error"], "daqp_max_error": daqp["max_error"],
                    "piqp_max_error": rows["piqp alone (eps 1e-12)"]["max_error"],
                    "cache_over_daqp": round(cache["us_per_qp"] / daqp["us_per_qp"], 2)})
    return out


def format_zoo(res: dict) -> list[str]:
    """Markdown lines of the zoo, the 6-mode plant against the plain loop and the recorded QPs."""
    lines = []
    if res.get("zoo"):
        lines += ["", "| plant zoo | fault | controller | µs/step | CPU µs/step | runs/ray | steps/ray | "
                  "s/ray | statuses | misses solved by |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in res["zoo"]:
            if "us_per_step" not in r:
                lines.append(f"| {r['plant']} | {r.get('fault', '–')} | {r.get('controller', '–')} | "
                             f"– | – | – | – | – | {r['error']} | |")
                continue
            st = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
            by = ", ".join(f"{k} {v}" for k, v in r["solved_by"].items())
            lines.append(f"| {r['plant']} ({r['rays']}, tol {r['tol']:g}) | {r['fault']} | "
                         f"{r['controller']} | {r['us_per_step']} | {r.get('cpu_us_per_step', '–')} | "
                         f"{r['runs_per_ray']} | "
                         f"{r['steps_per_ray']} | {r['s_per_ray']} | {st} | {by} |")
    if res.get("qp_replay"):
        lines += ["", "| recorded QPs | controller | QPs | cache fresh µs | cache warm µs | DAQP alone µs | "
                  "piqp µs | max error cache / DAQP / piqp |", "|---|---|---|---|---|---|---|---|"]
        for r in res["qp_replay"]:
            lines.append(f"| {r['plant']} {r['fault']} {r['rays']} | {r['controller']} | {r['qps']} | "
                         f"{r['cache_fresh_us']} | {r['cache_warm_us']} | {r['daqp_us']} | {r['piqp_us']} | "
                         f"{r['cache_max_error']:.1e} / {r['daqp_max_error']:.1e} / "
                         f"{r['piqp_max_error']:.1e} |")
    if res.get("box6_vs_plain"):
        lines += ["", "| 6-mode plant vs plain loop | controller | plain s/ray | ours s/ray | ratio |",
                  "|---|---|---|---|---|"]
        for r in res["box6_vs_plain"]:
            if "error" in r:
                lines.append(f"| box6 | – | {r['error']} | | |")
                continue
            lines.append(f"| box6 {r['fault']} ({r['rays_timed']} rays, {r['steps_per_sim']} steps/sim) | "
                         f"{r['controller']} | {r['plain_s_per_ray']} | {r['ours_s_per_ray']} | "
                         f"{r['ratio']}× |")
    return lines
