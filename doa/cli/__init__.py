"""The command line (typer): the only layer that writes to the terminal.

Modules: ``app``, ``display``, ``errors``, ``plot``, ``text``.
The names below are loaded on first use (importing the
package imports none of its modules), so a worker pays only for what it asks.
"""

from doa.core.lazy import lazy_exports

_EXPORTS = {
    "main": "app",
    "print_table": "app",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
