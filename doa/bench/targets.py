"""The rows of the speed targets (``doa bench``): what is measured against what, each as a ratio or a time.

* :func:`fused_step` — the fused step itself (one mat-vec of the fused matrix and a ``min`` over its margins)
  as numpy calls from Python and, when numba is installed, compiled (the arithmetic limit);
* :func:`plain_vs_process` — a whole ``doa estimate`` process (one core) against the plain loop (piqp on
  every step, leaving the NCR the only early exit) on the same rays;
* :func:`sweep_extrapolation` — the stuck sweep at ``sphere:4096``: rays of a few stuck positions searched,
  the seconds per ray extrapolated to the whole sweep on the machine's cores;
* :func:`targets` — every row of the targets table beside its target.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from doa.estimator.bisection import search_ray
from doa.estimator.rays import make_rays
from doa.loop.closedloop import ClosedLoop
from doa.plant.faultparams import apply_fault_params
from doa.plant.model import load_plant


def fused_step(plant_name: str = "mimo2x5", fault: str = "stuck", reps: int = 20000) -> list[dict]:
    """µs per fused step (``v = F [x; 1]``, ``min v[n+1:a] > 0``) on the matrix of a real active set."""
    plant = load_plant(plant_name)
    D = make_rays("grid:4", plant.C, 0, (0, 1), None).D
    out = []
    kernel = _numba_kernel()
    for c in ("fca", "standard"):
        loop = ClosedLoop(plant, fault, c)
        search_ray(loop, D[1])
        fl = loop.fused
        F, a, _, _ = fl.fused(loop.ctl.qp.cache.last)
        xa = np.append(0.01 * D[1], 1.0)
        n1 = fl.n + 1
        dot, mn = np.dot, np.minimum.reduce
        times = []
        for _ in range(5):
            t0 = time.perf_counter_ns()
            for _ in range(reps):
                v = dot(F, xa)
                _ = mn(v[n1:a]) > 0.0
            times.append((time.perf_counter_ns() - t0) / reps / 1e3)
        row = {"plant": plant_name, "controller": c, "rows": int(F.shape[0]), "cols": int(F.shape[1]),
               "numpy_us": round(float(np.median(times)), 3)}
        if kernel is None:
            row["compiled_us"] = None
            row["compiled"] = "numba not installed"
        else:
            kernel(F, xa, n1, a, 10)  # compile
            ts = []
            for _ in range(5):
                t0 = time.perf_counter_ns()
                kernel(F, xa, n1, a, reps)
                ts.append((time.perf_counter_ns() - t0) / reps / 1e3)
            row["compiled_us"] = round(float(np.median(ts)), 4)
            row["compiled"] = "numba"
        out.append(row)
    return out


def _numba_kernel():
    """``reps`` fused steps in compiled code (mat-vec, then the min of the margins), or None without numba."""
    try:
        import numba
    except ImportError:
        return None

    @numba.njit(cache=False)
    def steps(F, xa, n1, a, reps):  # pragma: no cover  (compiled)
        ok = 0
        rows, cols = F.shape
        for _ in range(reps):
            m = np.inf
            for i in range(n1, a):
                s = 0.0
                for j in range(cols):
                    s += F[i, j] * xa[j]
                if s < m:
                    m = s
            ok += m > 0.0
        return ok

    return steps


def _plain_converges(loop: ClosedLoop, x0: np.ndarray, steps: int) -> bool:
    """Run the plain simulation: piqp every step, ``steps`` samples; leaving the NCR the only early exit."""
    ctl, ps, ncr = loop.ctl, loop.plant_step, loop.ncr
    x = x0.copy()
    for _ in range(steps):
        if ncr.left(x):
            return False
        z, st = ctl.qp.solve_direct(x)
        if st != "solved":
            return False
        x = ps.next(x, ps.clip(ctl.E @ z + ctl.e0))
    return bool(np.linalg.norm(x) <= 1e-6 * np.linalg.norm(x0))


def plain_seconds_per_ray(plant, fault: str, controller: str, D: np.ndarray, tol: float, steps: int) -> float:
    """Seconds per ray of the plain bisection (from ``[0, r_ncr]``, doubling where ``r_ncr`` is infinite)."""
    loop = ClosedLoop(plant, fault, controller)
    t0 = time.perf_counter()
    for d in D:
        r_lo, r_hi = 0.0, loop.ncr.radius(d)
        if not np.isfinite(r_hi):
            r = 1.0
            while r < 1e6 and _plain_converges(loop, r * d, steps):
                r_lo, r = r, 2 * r
            r_hi = r
        for _ in range(60):
            if r_hi - r_lo <= tol * r_hi:
                break
            r = 0.5 * (r_lo + r_hi)
            if _plain_converges(loop, r * d, steps):
                r_lo = r
            else:
                r_hi = r
    return (time.perf_counter() - t0) / len(D)


def _cli_wall(args: list[str]) -> float:
    """Wall seconds of one ``doa`` process (imports, rays, files and figures included)."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "doa", *args], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, env={**os.environ, "PYTHONHASHSEED": "0"})
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.decode().strip().splitlines()[-1])
    return wall


def plain_vs_process(faults=("none", "tighter", "stuck"), n_dirs: int = 14, tol: float = 1e-4,
                     plain_rays: int = 1, steps: int = 2000, repeats: int = 3,
                     controllers=("fca", "standard")) -> list[dict]:
    """Whole ``doa estimate`` process (``--jobs 1``, one controller) vs the plain loop on its rays.

    The plain loop is timed on ``plain_rays`` rays per fault (spread over the grid) and extrapolated to
    all ``len(faults) * n_dirs`` rays; the process is timed whole (median of ``repeats``).
    """
    plant = load_plant("mimo2x5")
    D = make_rays(f"grid:{n_dirs}", plant.C, 0, (0, 1), None).D
    pick = D[:: max(1, len(D) // plain_rays)][:plain_rays]
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for c in controllers:
            plain = sum(plain_seconds_per_ray(plant, f, c, pick, tol, steps) for f in faults) / len(faults)
            args = ["estimate", "--plant", "mimo2x5", *[a for f in faults for a in ("--fault", f)],
                    "--controller", c, "--rays", f"grid:{n_dirs}", "--tol", str(tol), "--jobs", "1",
                    "--quiet"]
            walls = [_cli_wall([*args, "--out", str(Path(tmp) / f"{c}-{k}.parquet")]) for k in range(repeats)]
            ours = float(np.median(walls))
            total = plain * len(D) * len(faults)
            out.append({"controller": c, "rays": len(D) * len(faults), "tol": tol,
                        "plain_s_per_ray": round(plain, 3), "plain_s_extrapolated": round(total, 1),
                        "process_s": round(ours, 2), "ratio": round(total / ours, 1)})
    return out


def sweep_extrapolation(positions=(-1.0, 0.0, 1.0), rays_per_run: int = 32, total_rays: int = 4096,
                        n_positions: int = 9) -> dict:
    """Seconds of the stuck sweep at ``sphere:total_rays`` extrapolated from the first rays of a few runs.

    Each (position, controller) run searches the first ``rays_per_run`` rays of ``sphere:total_rays``
    with a fresh loop (the active-set cache warms within a run, so the extrapolation is an upper bound);
    seconds per ray times ``n_positions * 2 * total_rays`` rays over the machine's cores.
    """
    plant0 = load_plant("mimo2x5")
    D = make_rays(f"sphere:{total_rays}", plant0.C, 0, (0, 1), None).D[:rays_per_run]
    per = {}
    for c in ("fca", "standard"):
        secs = []
        for p in positions:
            plant = apply_fault_params(plant0, {"stuck_actuator": 2, "stuck_position": p}, ("stuck",))
            loop = ClosedLoop(plant, "stuck", c)
            t0 = time.perf_counter()
            for d in D:
                search_ray(loop, d)
            secs.append((time.perf_counter() - t0) / len(D))
        per[c] = float(np.mean(secs))
    cores = os.cpu_count() or 1
    total = sum(per.values()) * n_positions * total_rays / min(cores, 2)
    return {"rays": f"sphere:{total_rays}", "runs": n_positions * 2, "rays_timed_per_run": rays_per_run,
            "positions_timed": list(positions), "s_per_ray": {c: round(s, 4) for c, s in per.items()},
            "cores": min(cores, 2), "extrapolated_s": round(total, 1)}


def runs_per_ray(plant_name: str = "mimo2x5", fault: str = "stuck", rays: str = "sphere:128",
                 tol: float = 1e-4) -> list[dict]:
    """Count closed-loop runs per ray of :func:`search_ray` and of a plain bisection of the same rays.

    The plain bisection of ``[0, r_ncr]`` simulates every radius on its way to the final bracket
    (:func:`~doa.estimator.bisection.path_end` counts them from the bracket, exactly where the converging
    radii form an interval) and the three star-check radii; a retried undecided run counts twice in both.
    """
    from doa.estimator.bisection import STAR_CHECK

    plant = load_plant(plant_name)
    D = make_rays(rays, plant.C, 0, (0, 1), None).D
    out = []
    for c in ("fca", "standard"):
        loop = ClosedLoop(plant, fault, c)
        t0 = time.perf_counter()
        res = [search_ray(loop, d, tol=tol) for d in D]
        wall = time.perf_counter() - t0
        plain = []
        for r in res:
            if not np.isfinite(r.r_ncr) or r.status not in ("ok", "ok_simulated"):
                continue
            retries = r.n_sims - r.n_bisect - len(STAR_CHECK)  # undecided runs retried, the same in both
            plain.append(_plain_radii(r.r_ncr, tol, r.r_lo) + len(STAR_CHECK) + retries)
        at_top = sum(r.r_hi == r.r_ncr for r in res)
        out.append({"plant": plant_name, "fault": fault, "rays": rays, "tol": tol, "controller": c,
                    "runs_per_ray": round(float(np.mean([r.n_sims for r in res])), 2),
                    "bisection_runs_per_ray": round(float(np.mean([r.n_bisect for r in res])), 2),
                    "plain_runs_per_ray": round(float(np.mean(plain)), 2) if plain else None,
                    "steps_per_ray": round(float(np.mean([r.n_steps for r in res])), 1),
                    "rays_ending_at_r_ncr": int(at_top), "wall_s": round(wall, 2)})
    return out


def _plain_radii(r_ncr: float, tol: float, r_lo: float) -> int:
    """Count the radii a plain bisection of ``[0, r_ncr]`` simulates to reach the bracket from ``r_lo``."""
    from doa.estimator.bisection import path_length

    return path_length(0.0, r_ncr, tol, r_lo)


def _fmt(v, unit: str = "") -> str:
    return "–" if v is None else f"{v}{unit}"


def targets(res: dict) -> list[dict]:
    """List the targets and this run's figures: ``what``, ``now``, ``target``, ``met`` (None: not run)."""
    rows = []
    thr = {r["controller"]: r["us_per_step"] for r in res.get("throughput", [])}
    if thr:
        rows.append({"what": f"MPC steps inside an estimate (µs/step, {res['throughput'][0]['rays']})",
                     "now": ", ".join(f"{c} {v} µs" for c, v in thr.items()), "target": "≤ 1 µs both",
                     "met": all(v <= 1.0 for v in thr.values())})
    fs = res.get("fused_step", [])
    if fs:
        comp = [r["compiled_us"] for r in fs if r.get("compiled_us") is not None]
        now = ", ".join(f"{r['controller']} {r['rows']}×{r['cols']}: numpy {r['numpy_us']} µs"
                        + (f", compiled {r['compiled_us']} µs" if r.get("compiled_us") is not None else "")
                        for r in fs)
        rows.append({"what": "the fused step itself (mat-vec + min)", "now": now,
                     "target": "~0.1 µs compiled",
                     "met": (max(comp) <= 0.15) if comp else None})
    for r in res.get("runs_per_ray", []):
        rows.append({"what": f"runs per ray, {r['plant']} {r['rays']} {r['fault']} at tol {r['tol']:g} "
                             f"({r['controller']})",
                     "now": (f"{r['runs_per_ray']} ({r['bisection_runs_per_ray']} to bracket, the rest star "
                             f"checks and retries; a plain bisection: {r['plain_runs_per_ray']}; "
                             f"{r['rays_ending_at_r_ncr']} rays end at r_ncr)"),
                     "target": "≤ 6", "met": r["runs_per_ray"] <= 6})
    for w in res.get("walls", []):
        if "speedup_2_over_1" not in w:
            continue
        goal = wall_goal(w["what"])
        now = f"{w['speedup_2_over_1']}× ({w['jobs1']['wall_s']} s / {w['jobs2']['wall_s']} s)"
        if "amdahl_bound_2" in w:  # the estimate phase's own speed-up, and the bound the rest sets
            now += (f"; estimate phase {w['phase_speedup_2_over_1']}× ({w['jobs1']['estimate_phase_s']} s / "
                    f"{w['jobs2']['estimate_phase_s']} s), whole-process bound {w['amdahl_bound_2']}×")
        rows.append({"what": f"{w['what']}: --jobs 2 over --jobs 1 (whole process)", "now": now,
                     "target": f"≥ {goal}×", "met": w["speedup_2_over_1"] >= goal})
    fr = res.get("first_ray")
    if fr and "error" not in fr:
        rows.append({"what": "fresh `doa estimate` process to the end of its first ray (--jobs 1)",
                     "now": (f"{fr['to_first_ray_s']} s (bare interpreter {fr['interpreter_s']}; in the "
                             f"process: CLI imported at {fr['cli_import_s']}, first ray from "
                             f"{fr['first_ray_start_s']} to {fr['first_ray_end_s']} s)"),
                     "target": "≤ 0.5 s", "met": fr["to_first_ray_s"] <= 0.5})
    for r in res.get("plain_vs_process", []):
        what = f"{r['rays']} rays at tol {r['tol']:g}, whole process vs plain loop ({r['controller']})"
        rows.append({"what": what,
                     "now": f"{r['ratio']}× ({r['plain_s_extrapolated']} s / {r['process_s']} s)",
                     "target": "≥ 20×", "met": r["ratio"] >= 20})
    for r in res.get("ratios", []):
        if r["plant"] == "admire" and r["controller"] == "standard":
            rows.append({"what": "ADMIRE standard step vs the straightforward piqp step",
                         "now": f"{r['piqp_over_step']}×", "target": "≥ 10×",
                         "met": r["piqp_over_step"] >= 10})
    rows += _zoo_targets(res)
    sw = res.get("sweep")
    if sw:
        what = f"stuck sweep at {sw['rays']} ({sw['runs']} runs, extrapolated, {sw['cores']} cores)"
        rows.append({"what": what, "now": f"{sw['extrapolated_s']} s", "target": "< 180 s",
                     "met": sw["extrapolated_s"] < 180})
    return rows


def _zoo_targets(res: dict) -> list[dict]:
    """Target rows of the 6-mode plant against the plain loop, recorded QPs and the plant zoo."""
    rows = []
    for r in res.get("box6_vs_plain", []):
        if "error" in r:
            continue
        rows.append({"what": f"decoupled 6-mode plant (box6 {r['fault']}), search vs plain "
                             f"piqp-per-step loop ({r['controller']})",
                     "now": f"{r['ratio']}× ({r['plain_s_per_ray']} s / {r['ours_s_per_ray']} s per ray)",
                     "target": "≥ 10×", "met": r["ratio"] >= 10})
    for r in res.get("qp_replay", []):
        rows.append({"what": f"in-search µs per QP on {r['qps']} recorded QPs ({r['plant']} {r['fault']} "
                             f"{r['rays']}, {r['controller']}), vs DAQP hot-started alone",
                     "now": (f"{r['cache_over_daqp']}× ({r['cache_fresh_us']} µs / {r['daqp_us']} µs; warm "
                             f"second pass {r['cache_warm_us']} µs; piqp {r['piqp_us']} µs)"),
                     "target": "≤ 0.5×", "met": r["cache_over_daqp"] <= 0.5})
    # CPU µs per step decide (a shared machine's load changes the wall µs of one short search by 2-4x);
    # the wall figures are printed beside them
    zoo = [r for r in res.get("zoo", []) if "us_per_step" in r]
    key = "cpu_us_per_step" if zoo and all("cpu_us_per_step" in r for r in zoo) else "us_per_step"
    us = {(r["plant"], r["controller"]): r[key] for r in zoo}
    wall = {(r["plant"], r["controller"]): r["us_per_step"] for r in zoo}
    if us:
        worst, best = max(us, key=us.get), min(us, key=us.get)
        ratio = round(us[worst] / us[best], 1)
        kind = "CPU µs" if key == "cpu_us_per_step" else "µs"
        rows.append({"what": f"plant zoo: {kind} per step inside an estimate, slowest plant over fastest",
                     "now": (f"{ratio}× ({' '.join(worst)} {us[worst]} µs / {' '.join(best)} {us[best]} µs; "
                             f"wall {wall[worst]} / {wall[best]} µs)"),
                     "target": "< 10×", "met": ratio < 10})
    return rows


def wall_goal(what: str) -> float:
    """Return the ``--jobs 2`` over ``--jobs 1`` target of a whole-process row (issue 22's table)."""
    if what.startswith("run"):
        return 1.5  # jobs/figs10-12.toml, a mid-sized job
    if "sphere" in what:
        return 1.8  # search-bound work
    return 0.95  # the default estimate: two workers never slower


def format_targets(rows: list[dict]) -> list[str]:
    """Markdown lines of :func:`targets`."""
    lines = ["| target row | this run | target | met |", "|---|---|---|---|"]
    for r in rows:
        met = "–" if r["met"] is None else ("✓" if r["met"] else "✗")
        lines.append(f"| {r['what']} | {r['now']} | {r['target']} | {met} |")
    return lines
