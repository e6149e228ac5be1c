"""Finding plant files: the plants shipped with the package, then the user's folders.

Search order (the first folder holding ``NAME.toml`` wins, like ``PATH``):

1. folders given with the CLI's global option ``--plants-dir`` (:func:`set_plants_dirs`), in order;
2. the folders of the environment variable ``DOA_PLANTS`` (a path list, ``:``-separated on POSIX);
3. the plants shipped with the tool: package data ``doa.plants`` (the repository's top-level ``plants/``
   folder, mapped into the package by ``pyproject.toml``), found with :mod:`importlib.resources`, so an
   editable install, ``pip install .`` and a built wheel all find them.

A user plant with the name of a shipped one shadows it (``doa plants`` says so).  A plant file is data
(read with :mod:`tomllib`, never executed); its content hash is the SHA-256 of its bytes.
"""

from __future__ import annotations

import hashlib
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from doa.core.errors import DoaError, PlantError, unknown_name
from doa.plant.keys import NAME_RE

ENV = "DOA_PLANTS"
PACKAGE = "doa.plants"
_cli_dirs: list[Path] = []


def set_plants_dirs(dirs) -> None:
    """Folders searched first for plant names (the CLI's ``--plants-dir``); an empty list clears them."""
    folders = [Path(d) for d in dirs or ()]
    for f in folders:
        if not f.is_dir():
            raise PlantError(f"--plants-dir: got {str(f)!r}, expected an existing folder of plant files")
    _cli_dirs[:] = folders


@dataclass(frozen=True)
class PlantEntry:
    """One plant file on the search path: its name (file stem), location and source."""

    name: str
    path: Path
    source: str  # "--plants-dir", "DOA_PLANTS" or "package"
    shadowed: bool = False


def search_path() -> list[tuple[Path, str]]:
    """``(folder, source)`` in search order (see the module docstring)."""
    env = [Path(p) for p in os.environ.get(ENV, "").split(os.pathsep) if p]
    return [*((d, "--plants-dir") for d in _cli_dirs), *((d, ENV) for d in env),
            (package_folder(), "package")]


def package_folder() -> Path:
    """Return the folder of the shipped plant files (package data ``doa.plants``)."""
    return Path(str(resources.files(PACKAGE)))


def plant_entries() -> list[PlantEntry]:
    """Every plant file on the search path, in search order, later ones of a name marked shadowed."""
    seen: set[str] = set()
    out = []
    for folder, source in search_path():
        if not folder.is_dir():
            continue
        for p in sorted(folder.glob("*.toml")):
            out.append(PlantEntry(p.stem, p, source, p.stem in seen))
            seen.add(p.stem)
    return out


def available_plants() -> list[str]:
    """Names of the plants on the search path (each once)."""
    return sorted({e.name for e in plant_entries()})


def find_plant(name: str) -> Path:
    """Return the file of plant ``name`` (first on the search path); an unknown name lists the valid ones."""
    if NAME_RE.fullmatch(name):
        for folder, _ in search_path():
            p = folder / f"{name}.toml"
            if p.is_file():
                return p
    raise unknown_name("plant", name, available_plants())


def is_path(name_or_path) -> bool:
    """Whether a plant reference is a file path (it ends in ``.toml``) rather than a name."""
    return Path(name_or_path).suffix == ".toml"


def read_plant_file(name_or_path) -> tuple[dict, str, str]:
    """Return ``(data, where, sha256)`` of a plant given by name or path (``where``: the file)."""
    p = Path(name_or_path) if is_path(name_or_path) else find_plant(str(name_or_path))
    if not p.is_file():
        raise PlantError(f"{p}: plant file not found")
    from doa.core.outputs import check_nesting

    raw = p.read_bytes()
    try:
        data = tomllib.loads(raw.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PlantError(f"{p}: malformed TOML: {exc}") from None
    except RecursionError:
        raise PlantError(f"{p}: nested too deeply to read (arrays or tables hundreds deep)") from None
    try:
        check_nesting(data, str(p))
    except DoaError as exc:
        raise PlantError(str(exc)) from None
    return data, str(p), hashlib.sha256(raw).hexdigest()
