"""Results: the declared Parquet schema and its verified reader/writer, summaries, projections, tables.

Modules: ``metrics``, ``projection``, ``schema``, ``support``, ``tables``, ``verify``, ``volume``.  The names
below are loaded on first use (importing the package imports none of its modules), so a worker pays only for
what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "BRIEF_COLUMNS": "metrics",
    "LEVEL": "metrics",
    "METRIC_COLUMNS": "metrics",
    "N_BOOT": "metrics",
    "brief": "metrics",
    "fraction_greater": "metrics",
    "is_grid": "metrics",
    "plane_outputs": "metrics",
    "polygon_area": "metrics",
    "radius": "metrics",
    "shoelace": "metrics",
    "summarize": "metrics",
    "summarize_file": "metrics",
    "summary_records": "metrics",
    "sweep_params": "metrics",
    "volume_ratio": "metrics",
    "homogeneity": "projection",
    "hull_area": "projection",
    "lq_equivalent_Rv": "projection",
    "projection_areas": "projection",
    "slice_areas": "projection",
    "KEY": "schema",
    "file_kind": "schema",
    "plant_metadata": "schema",
    "read_metadata": "schema",
    "read_results": "schema",
    "read_verified": "schema",
    "to_table": "schema",
    "write_atomic": "schema",
    "polytope_projection": "support",
    "projection_summary": "support",
    "read_projection": "support",
    "markdown_table": "tables",
    "write_markdown": "tables",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
