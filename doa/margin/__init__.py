"""Margins: how far a verdict of the paper holds, bisected per method (``[margin]`` jobs).

Modules: ``estimate``, ``figures``, ``job``, ``probes``, ``spec``, ``table``.  The names below are loaded on
first use (importing the package imports none of its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "write_margin_figures": "figures",
    "margin_job_file": "job",
    "run_margins": "job",
    "parse_margin_job": "spec",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
