"""One exception family for the package.

Bad input is an exception (raised once, at load time, naming the file, the field, the value received and
what was expected); outcomes of a computation (a diverging simulation, a failed QP solve) are values.
"""

from __future__ import annotations


class DoaError(ValueError):
    """Base class of every error the package raises on bad input."""


class PlantError(DoaError):
    """A plant file or plant definition is malformed or inconsistent."""


class FaultError(DoaError):
    """A fault scenario cannot be realised (rank loss, origin not admissible, bad index)."""


class JobError(DoaError):
    """A job file, ray specification or estimate option is invalid."""


class ResultsError(DoaError):
    """A results file is missing, unreadable or not written by this tool."""


class ScenarioError(JobError):
    """A scenario job file is invalid."""


class AllocatorError(DoaError):
    """An allocator was given an invalid parameter."""


class ControllerError(DoaError):
    """A controller name, parameter or capability does not fit the request (e.g. a non-estimable one)."""


class MarginError(JobError):
    """A margin job file is invalid."""


def unknown_name(kind: str, name: str, valid) -> DoaError:
    """Return the error for an unknown registry name, listing the valid ones."""
    return DoaError(f"unknown {kind} {name!r}; valid: {', '.join(sorted(valid))}")


class CorruptResults(ResultsError):
    """A results file of this tool that fails its checksums or consistency checks."""
