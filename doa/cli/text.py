"""Text the CLI shows, built without printing: plant listings, plant descriptions, job outcomes, event lines.

Every function returns strings (or lists of lines); :mod:`doa.cli.app` writes them to the terminal.
"""

from __future__ import annotations

import json

import numpy as np

from doa.core.errors import DoaError


def plants_listing() -> tuple[list[str], list[str]]:
    """Lines of ``doa plants`` (name, source, sizes, faults, description) and the errors of invalid files."""
    from doa.plant.files import plant_entries
    from doa.plant.model import load_plant

    bad = []
    rows = [("name", "source", "n", "d", "m", "faults", "description")]
    for e in plant_entries():
        source = "package" if e.source == "package" else f"{e.source} {e.path.parent}"
        if e.shadowed:
            rows.append((e.name, source, "", "", "", "(shadowed by an earlier folder)", ""))
            continue
        try:
            p = load_plant(e.path)
        except DoaError as exc:
            bad.append(str(exc))
            continue
        rows.append((e.name, source, str(p.n), str(p.d), str(p.m), ", ".join(p.faults), p.description))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)) + "  " + r[6] for r in rows]
    return lines, bad


def fault_line(f) -> str:
    """One line describing a fault: its description, stuck actuators and effectiveness gains."""
    what = []
    if f.stuck:
        what.append("stuck " + ", ".join(f"{i + 1} at {pos:g}" for i, pos in f.stuck))
    if not f.nominal_effectiveness:
        what.append("effectiveness " + ", ".join(f"{k:g}" for k in f.gains))
    return f"{f.description}" + (f"  [{'; '.join(what)}]" if what else "")


def plant_description(p) -> list[str]:
    """Lines of ``doa plant NAME``: sizes, names, limits, eigenvalues, faults."""
    eig = np.linalg.eigvals(p.A)
    lines = [f"{p.name}: {p.description}", f"  file: {p.path}",
             f"  n={p.n} states, d={p.d} virtual controls, m={p.m} actuators, k={p.k} outputs, Ts={p.Ts:g} s",
             f"  states: {', '.join(p.state_names)}", f"  outputs: {', '.join(p.output_names)}",
             "  actuators: " + ", ".join(f"{a} [{lo:g}, {hi:g}]" for a, lo, hi
                                         in zip(p.actuator_names, p.limits.lo, p.limits.hi, strict=True)),
             f"  eigenvalues of A: max |λ| = {np.abs(eig).max():.6g}, "
             f"{int(np.sum(np.abs(eig) > 1 + 1e-9))} outside the unit circle, "
             f"{int(np.sum(np.abs(np.abs(eig) - 1) <= 1e-9))} on it",
             f"  controller: N={p.defaults.N}", "  faults:"]
    width = max(len(f) for f in p.faults)
    lines += [f"    {f.name.ljust(width)}  {fault_line(f)}" for f in p.faults.values()]
    return lines + ["  (--json for the matrices)"]


def event_line(kind: str, ev: dict) -> str | None:
    """Return the progress line of one job event (a sweep run, a scenario method, margins), or None."""
    if kind == "run":  # one (point, controller) estimate of a sweep
        bad = f", infeasible: {', '.join(ev['infeasible'])}" if ev["infeasible"] else ""
        return (f"run {ev['index'] + 1}/{ev['total']} {ev['controller']:8s} {json.dumps(ev['point'])}: "
                f"{ev['rows']} rows, {ev['computed']} searched, {ev['wall_s']:.1f} s{bad}")
    if kind == "method":  # one method of a scenario
        return (f"method {ev['index'] + 1}/{ev['total']} {ev['key']}: {ev['samples']} samples, "
                f"{ev['final_status']}, {ev['wall_s']:.1f} s")
    if kind == "margin":
        return f"margins {ev['done']}/{ev['total']} {ev['label']}"
    return None


def outcome_lines(kind: str, res, quiet: bool) -> list[str]:
    """Return what a sweep, scenario or margin job did: its tables (unless quiet), the files written."""
    from doa.results.tables import markdown_table

    lines = []
    if kind == "sweep":
        if not quiet:
            lines.append(markdown_table(res.summary).rstrip())
        rows = res.rows
        lines.append(f"wrote {rows.attrs['path']} ({len(rows)} rows, {rows.attrs['computed']} rays searched, "
                     f"{res.wall_s:.1f} s)")
        lines += [f"wrote {p}" for p in res.figures if p.suffix == ".png"]
    elif kind == "scenario":
        for name, tab in res.tables.items() if not quiet else ():
            lines += [f"Table {name}", markdown_table(tab.drop(columns=["key"])).rstrip()]
        lines += [f"wrote {p}" for p in res.figures]
        lines.append(f"wrote {res.path} ({len(res.records)} rows)")
    elif kind == "margin":
        for name, tab in res.tables.items() if not quiet else ():
            lines += [f"{name}:", markdown_table(tab).rstrip()]
        lines += [f"wrote {p}" for p in res.figures]
        lines.append(f"wrote {res.path} ({len(res.rows)} rows, {res.wall_s:.1f} s)")
    return lines


def jobs_listing() -> list[str]:
    """Lines of ``doa jobs``: each shipped job's name, kind and the first line of its leading comment."""
    from doa.core.jobfiles import jobs_folder, read_job, shipped_jobs

    rows = []
    for p in shipped_jobs():
        kind = read_job(p)[0]
        lines = p.read_text().splitlines()
        comment = next((ln.lstrip("# ").strip() for ln in lines if ln.startswith("#")), "")
        rows.append((p.stem, kind, comment))
    width = max((len(r[0]) for r in rows), default=0)
    lines = [f"{name:<{width}}  {kind:<8}  {comment}".rstrip() for name, kind, comment in rows]
    return lines + [f"({len(rows)} jobs in {jobs_folder()}; run one with: doa run NAME)"]
