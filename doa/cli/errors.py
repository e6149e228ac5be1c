"""One-line errors and readable help for the command line (used by :mod:`doa.cli.app`).

Bad input prints one line ``doa: error: ...`` on stderr and exits with code 2 (``--debug`` shows the
traceback instead); SIGTERM and SIGINT exit with ``128 + signal`` after one line; resource exhaustion
(memory, input nested too deeply, a library that cannot load under a memory limit) is one line and exit 2.
"""

from __future__ import annotations

import functools
import os
import sys
from typing import Callable

import typer

from doa.core.errors import DoaError

_state = {"debug": False}

# the least address space (ulimit -v) a doa command is let start with: below it numpy's and scipy's OpenBLAS,
# pyarrow and the worker pool fail at start in ways no handler can turn into one line (measured on the
# estimate, its two-worker pool and simulate: OpenBLAS spinning at 200-300 MB and ignoring SIGTERM, aborting
# at 600 MB, a worker pool hanging at 800 MB); see README, assumptions
MIN_ADDRESS_SPACE_MB = 1536


def _readable_metavars() -> None:
    """Show option types in ``--help`` as click does (``TEXT``, ``INTEGER``, ``PATH``; flags none).

    This typer prints Python annotations instead (``<bool>`` for a flag, ``<list[str]>`` for a repeatable
    option); an option with its own ``metavar`` keeps it.
    """
    base = getattr(typer.core, "_TyperParameter", None)
    if base is None or not hasattr(base, "display_type") or getattr(base, "_doa_readable", False):
        return
    original = base.display_type
    names = {"str": "TEXT", "int": "INTEGER", "float": "FLOAT", "Path": "PATH", "bool": ""}

    def display_type(self, ctx):
        if getattr(self, "is_flag", False):
            return ""
        label = original(self, ctx)
        if not (isinstance(label, str) and label.startswith("<") and label.endswith(">")):
            return label
        inner = label[1:-1].removeprefix("list[").removesuffix("]")
        return names.get(inner, inner.upper())

    base.display_type = display_type
    base._doa_readable = True


def check_address_space(limit: int | None = None) -> None:
    """Refuse to start under an address-space limit below :data:`MIN_ADDRESS_SPACE_MB`: one line, exit 2.

    ``limit`` is the soft ``RLIMIT_AS`` in bytes (default: this process's; unlimited passes).  Checked
    before numpy is imported, since under such a limit its import or first call can hang in OpenBLAS.
    """
    if limit is None:
        try:
            import resource
        except ImportError:  # pragma: no cover  (not POSIX: no such limit)
            return
        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
        if limit == resource.RLIM_INFINITY:
            return
    if limit < 0 or limit >= MIN_ADDRESS_SPACE_MB * 2**20:
        return
    typer.echo(f"doa: error: the address-space limit (ulimit -v) is {limit // 2**20} MB; doa needs at "
               f"least {MIN_ADDRESS_SPACE_MB} MB (numpy's and scipy's OpenBLAS, pyarrow and the worker pool "
               "map it at start); raise the limit", err=True)
    sys.exit(2)


def _click_errors() -> tuple[type, ...]:
    """Return click's ``ClickException`` classes: typer's own copy of click (recent typer) and click's."""
    import importlib

    found = []
    for name in ("typer._click.exceptions", "click.exceptions"):
        try:
            found.append(importlib.import_module(name).ClickException)
        except (ImportError, AttributeError):
            pass
    return tuple(found)


def run(app) -> int:
    """Run the typer ``app`` on ``sys.argv`` and return its exit status; a usage error is one line, status 2.

    click's own handling of bad option values and unknown options (standalone mode) prints a usage box of
    five lines or more; here its message becomes ``doa: error: <command>: <message> (see <command> --help)``.
    """
    try:
        rv = app(standalone_mode=False, prog_name="doa")
    except typer.Abort:  # click's EOF / Ctrl-C outside a command's own handler
        typer.echo("doa: interrupted", err=True)
        return 130
    except Exception as exc:
        if not isinstance(exc, _click_errors()):
            raise
        msg = " ".join(exc.format_message().split())
        if not hasattr(exc, "ctx"):  # another of click's errors (a file it could not open): bad input too
            typer.echo(f"doa: error: {msg}", err=True)
            return 2
        if not msg:  # no arguments: the help is printed (no_args_is_help), status 2 as click gives it
            return 2
        where = exc.ctx.command_path if exc.ctx is not None else "doa"
        typer.echo(f"doa: error: {where}: {msg} (see {where} --help)", err=True)
        return 2
    return rv if isinstance(rv, int) and not isinstance(rv, bool) else 0


def _fail(msg: str) -> None:
    typer.echo(f"doa: error: {msg}", err=True)
    raise typer.Exit(2)


def handles_errors(fn: Callable) -> Callable:
    """Bad input (DoaError, unreadable files) is one line on stderr and exit 2; SIGTERM/SIGINT 143/130.

    Resource exhaustion (memory, a file nested too deep to read, a library that cannot load for lack of
    memory) is one line and exit 2 as well; ``--debug`` shows the traceback of any of them.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from doa.core.signals import Interrupted, Stop

        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except Interrupted as exc:
            typer.echo(f"doa: {exc}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("doa: interrupted", err=True)
            raise typer.Exit(130) from None
        except Stop as exc:
            typer.echo(f"doa: interrupted (signal {exc.signum}); nothing was written", err=True)
            raise typer.Exit(128 + exc.signum) from None
        except BrokenPipeError:  # the reader of our output went away (| head): stop quietly, as cat does
            sys.stdout = open(os.devnull, "w")  # no second error when Python flushes stdout at exit
            raise typer.Exit(141) from None
        except (DoaError, OSError, MemoryError, RecursionError, ImportError) as exc:
            if _state["debug"]:
                raise
            _fail(error_line(exc))

    return wrapper


def error_line(exc: BaseException) -> str:
    """Return the one-line message of an error ``handles_errors`` reports."""
    if isinstance(exc, DoaError):
        return " ".join(str(exc).split())  # one line, whatever the message holds
    if isinstance(exc, MemoryError):
        return ("out of memory (a limit such as ulimit -v, or the machine's memory); free memory or lower "
                "the work")
    if isinstance(exc, RecursionError):
        return ("input nested too deeply to read (a plant or job file with arrays or tables nested hundreds "
                "deep)")
    if isinstance(exc, ImportError):
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        return f"a library failed to load ({first}); under a memory limit (ulimit -v) raise it"
    where = getattr(exc, "filename", None)
    return f"{where}: {exc.strerror or exc}" if where else str(exc.strerror or exc)
