"""The reproduction report and its claims, regenerated from stored results.

Modules: ``build``, ``claims``, ``claims_domain``, ``claims_examples``, ``claims_table``, ``domain``,
``knowledge``, ``sections``.  The names below are loaded on first use (importing the package imports none of
its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "build_report": "build",
    "Evidence": "claims",
    "interval_text": "claims",
    "range_text": "claims",
    "knowledge_section": "knowledge",
    "relative_size": "knowledge",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
