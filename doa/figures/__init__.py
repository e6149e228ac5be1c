"""Figures of estimated domains in the output plane (the paper's Figs. 10-12).

Modules: ``domain``, ``marks``.  The names below are loaded on first use (importing the package imports
none of its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "COLORS": "domain",
    "LABELS": "domain",
    "axis_label": "domain",
    "display_unit": "domain",
    "figure_formats": "domain",
    "figure_stem": "domain",
    "plot_doa": "domain",
    "plot_figs10_12": "domain",
    "pyplot": "domain",
    "write_figures": "domain",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
