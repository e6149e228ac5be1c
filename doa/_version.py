"""The package version, in a module of its own: ``doa`` and its submodules import it without a cycle."""

__version__ = "0.2.0"
