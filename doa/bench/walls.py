"""Whole-process rows of ``doa bench``: wall time and peak memory of ``doa`` commands with 1 and 2 workers.

Each run is a fresh ``doa`` process (imports, worker start-up, files and figures included).  The process
also reports how long its estimate phase took (the ``wrote ... (N rows, M rays computed, T s)`` line: the
configuration resolved and every ray searched); the rest (imports, figures, summary) does not shrink with
more workers.  From the ``--jobs 1`` run, :func:`amdahl_bound` gives the best whole-process speed-up that
``k`` workers could give if they halved, thirded, ... the estimate phase and nothing else changed.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
_PHASE = re.compile(r"rays computed, ([0-9.]+) s\)")


def _peak_tree_rss(proc: subprocess.Popen) -> tuple[float, float, float]:
    """Wait for ``proc``; return the peak summed RSS and PSS of its process tree and of one process, MB.

    RSS counts the shared libraries (numpy, scipy, ...) once per process; PSS shares them out, so the PSS
    sum is the tree's real footprint (Linux; NaN where the platform has no PSS).
    """
    try:
        import psutil
    except ImportError:
        proc.wait()
        return float("nan"), float("nan"), float("nan")
    root = psutil.Process(proc.pid)
    peak_sum = peak_pss = peak_one = 0.0
    while proc.poll() is None:
        try:
            procs = [root] + root.children(recursive=True)
            rss, pss = [], []
            for p in procs:
                try:
                    info = p.memory_full_info()
                    rss.append(info.rss)
                    pss.append(getattr(info, "pss", float("nan")))
                except psutil.Error:
                    pass
            peak_sum = max(peak_sum, sum(rss))
            peak_pss = max(peak_pss, sum(pss))
            peak_one = max(peak_one, max(rss, default=0))
        except psutil.Error:
            pass
        time.sleep(0.1)
    return peak_sum / 2**20, peak_pss / 2**20, peak_one / 2**20


def _run_cli(args: list[str], cwd: str) -> dict:
    """Run one ``doa`` process in ``cwd``: its wall time, peak memory and estimate phase (seconds)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as out:  # a file, not a pipe: a full pipe would block the child
        proc = subprocess.Popen([sys.executable, "-c", "from doa.cli.app import main; main()", *args],
                                cwd=cwd, stdout=out, stderr=subprocess.PIPE,
                                env={**os.environ, "PYTHONHASHSEED": "0"})
        peak_sum, peak_pss, peak_one = _peak_tree_rss(proc)
        wall = time.perf_counter() - t0
        out.seek(0)
        phase = _PHASE.search(out.read().decode(errors="replace"))
    err = proc.stderr.read().decode() if proc.stderr else ""
    row = {"wall_s": round(wall, 2), "peak_rss_mb": round(peak_sum, 1), "peak_pss_mb": round(peak_pss, 1),
           "peak_rss_one_process_mb": round(peak_one, 1)}
    if phase:
        row["estimate_phase_s"] = float(phase.group(1))
    if proc.returncode != 0:
        row["error"] = err.strip().splitlines()[-1] if err.strip() else f"exit {proc.returncode}"
    return row


def amdahl_bound(wall_s: float, phase_s: float, workers: int = 2) -> float:
    """Return the best speed-up of a ``wall_s``-s process if only its ``phase_s`` splits over ``workers``."""
    return wall_s / (wall_s - phase_s + phase_s / workers)


def _median_run(rs: list[dict]) -> dict:
    """One row of repeated runs: median wall and estimate phase, peak memory over them, every wall listed."""
    import statistics

    bad = [r for r in rs if "error" in r]
    if bad:
        return bad[0]
    row = {k: max(r[k] for r in rs) for k in ("peak_rss_mb", "peak_pss_mb", "peak_rss_one_process_mb")}
    row["wall_s"] = round(statistics.median(r["wall_s"] for r in rs), 2)
    if all("estimate_phase_s" in r for r in rs):
        row["estimate_phase_s"] = round(statistics.median(r["estimate_phase_s"] for r in rs), 2)
    row["walls_s"] = [r["wall_s"] for r in rs]
    return row


def wall_benchmarks(short: bool, memory_rays: int, repeats: int = 1) -> list[dict]:
    """Wall times (fresh processes) of the default estimate and a job file with 1 and 2 workers.

    The ``--jobs 1`` and ``--jobs 2`` runs alternate, ``repeats`` of each, each into a fresh output; a row
    holds their medians (a shared or throttled machine moves single runs by tens of per cent).
    """
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        job = REPO / "jobs" / ("smoke.toml" if short else "figs10-12.toml")
        cases = [("estimate mimo2x5 stuck grid:32", ["estimate", "--plant", "mimo2x5", "--fault", "stuck"],
                  repeats),
                 (f"run jobs/{job.name}", ["run", str(job), "--quiet"], repeats)]
        if not short:  # search-bound work: 1024 rays of FCA-MPC (one pair: ~40 s per --jobs 1 run)
            cases.append(("estimate mimo2x5 stuck sphere:1024 fca",
                          ["estimate", "--plant", "mimo2x5", "--fault", "stuck", "--controller", "fca",
                           "--rays", "sphere:1024", "--quiet"], max(1, repeats // 3)))
        for label, args, reps in cases:
            got: dict[int, list[dict]] = {1: [], 2: []}
            for k in range(reps):
                for jobs in (1, 2):
                    out = str(Path(tmp) / f"{len(runs)}-{jobs}-{k}.parquet")
                    got[jobs].append(_run_cli([*args, "--jobs", str(jobs), "--out", out], tmp))
            row = {"what": label, "repeats": reps, "jobs1": _median_run(got[1]),
                   "jobs2": _median_run(got[2])}
            j1, j2 = row["jobs1"], row["jobs2"]
            if "error" not in j1 and "error" not in j2:
                row["speedup_2_over_1"] = round(j1["wall_s"] / j2["wall_s"], 2)
                if "estimate_phase_s" in j1 and "estimate_phase_s" in j2:
                    row["phase_speedup_2_over_1"] = round(j1["estimate_phase_s"] / j2["estimate_phase_s"], 2)
                    row["amdahl_bound_2"] = round(amdahl_bound(j1["wall_s"], j1["estimate_phase_s"]), 2)
            runs.append(row)
        if memory_rays:
            out = str(Path(tmp) / "memory.parquet")
            r = _run_cli(["estimate", "--plant", "mimo2x5", "--fault", "stuck", "--rays",
                          f"grid:{memory_rays}", "--jobs", "2", "--out", out], tmp)
            runs.append({"what": f"estimate mimo2x5 stuck grid:{memory_rays}", "jobs2": r})
    return runs




_FIRST_RAY = """
import importlib.abc, importlib.util, json, os, sys, time
t0 = time.perf_counter()
marks = {}

class Hook(importlib.abc.MetaPathFinder):  # wrap the worker's search_ray once the CLI imports it
    def find_spec(self, name, path, target=None):
        if name != "doa.estimator.worker":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        run = spec.loader.exec_module
        def exec_module(module):
            run(module)
            search = module.search_ray
            def first(*args, **kwargs):
                marks["first_ray_start_s"] = time.perf_counter() - t0
                search(*args, **kwargs)
                marks["first_ray_end_s"] = time.perf_counter() - t0
                print(json.dumps(marks), flush=True)
                os._exit(0)
            module.search_ray = first
        spec.loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, Hook())
from doa.cli.app import main
marks["cli_import_s"] = time.perf_counter() - t0
sys.argv = ["doa", "estimate", "--plant", "mimo2x5", "--fault", "stuck", "--jobs", "1", "--quiet",
            "--out", sys.argv[1]]
main()
"""


def first_ray(repeats: int = 5) -> dict:
    """Return the seconds from a fresh ``doa estimate`` process (the default estimate) to its first ray.

    Each run is a fresh interpreter running the CLI; its ``search_ray`` is wrapped to end the process when
    the first ray's search returns.  ``to_first_ray_s``: the whole process from its start to then
    (interpreter start-up included), median of ``repeats``; the process's own marks (CLI imported, first ray
    started and ended, from its first line) and the bare interpreter (``python -c pass``) beside it, and the
    heavy modules loaded by then.
    """
    import statistics

    rows, bare, walls = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", "pass"], check=True)
            bare.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", _FIRST_RAY, str(Path(tmp) / f"{k}.parquet")],
                                  capture_output=True, text=True, cwd=tmp,
                                  env={**os.environ, "PYTHONHASHSEED": "0"})
            walls.append(time.perf_counter() - t0)
            if proc.returncode != 0 or not proc.stdout.strip():
                return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    out = {"interpreter_s": round(statistics.median(bare), 3),
           "to_first_ray_s": round(statistics.median(walls), 3), "walls_s": [round(w, 3) for w in walls]}
    for key in rows[0]:
        out[key] = round(statistics.median(r[key] for r in rows), 3)
    out["first_ray_s"] = round(statistics.median(r["first_ray_end_s"] - r["first_ray_start_s"]
                                                 for r in rows), 3)
    return out
