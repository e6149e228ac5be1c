"""Lazy re-exports for the stage packages (PEP 562).

``from doa.plant import Plant`` imports only the module that defines ``Plant``, so a worker that asks for the
closed loop never pays for pandas or matplotlib.
"""

from __future__ import annotations

import importlib


def lazy_exports(package: str, exports: dict[str, str]):
    """Return ``(__getattr__, __dir__, __all__)`` for ``package`` re-exporting ``exports`` (name -> module).

    A name is resolved on first access by importing ``package.module`` and is then cached in the package's
    namespace; an unknown name raises the usual :class:`AttributeError`.
    """
    names = sorted(exports)

    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        globals_ = importlib.import_module(package).__dict__
        globals_[name] = value
        return value

    def __dir__():
        return names

    return __getattr__, __dir__, names
