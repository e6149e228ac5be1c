"""Simulated runs (Examples 1-2 and scenario jobs), their files and figures.

Modules: ``figures``, ``files``, ``runs``, ``scenario_figures``, ``scenario_jobs``, ``scenarios``.  The names
below are loaded on first use (importing the package imports none of its modules), so a worker pays only for
what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "write_simulation_figures": "figures",
    "is_simulation_file": "files",
    "named_columns": "files",
    "read_simulation": "files",
    "record_columns": "files",
    "simulate_to_file": "files",
    "simulation_metadata": "files",
    "simulation_schema": "files",
    "write_simulation": "files",
    "SimulationSpec": "runs",
    "cost_js": "runs",
    "simulate": "runs",
    "plot_method": "scenario_figures",
    "region_polygons": "scenario_figures",
    "verdict": "scenario_figures",
    "workspace_exit": "scenario_figures",
    "run_scenario_job": "scenario_jobs",
    "Method": "scenarios",
    "Scenario": "scenarios",
    "Segment": "scenarios",
    "classify": "scenarios",
    "parse_scenario": "scenarios",
    "read_records": "scenarios",
    "read_scenario": "scenarios",
    "reference_signal": "scenarios",
    "run_scenario": "scenarios",
    "scenario_tables": "scenarios",
    "segment_rows": "scenarios",
    "write_scenario": "scenarios",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
