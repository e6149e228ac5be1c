"""The package's shape: no import cycles, stages import only the stages below them, no module over 400 lines,
terminal output only in the CLI layer, every module imported by a test."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "doa"
CLI_LAYER = {"cli", "bench", "__main__"}
MAX_LINES = 400
# The stages of doa/, lowest first: a module may import its own stage and the stages of lower levels, never a
# stage of its own level or above (imports inside functions count).  doa/__init__.py, __main__.py and
# _version.py sit outside the stages; only _version may be imported by a stage.
LAYERS = [
    ["core"],
    ["plant"],
    ["qp"],
    ["controllers"],
    ["loop"],
    ["results"],
    ["figures"],
    ["simulation", "estimator"],
    ["sweep", "margin"],
    ["report", "bench"],
    ["cli"],
]
LEVEL = {stage: i for i, level in enumerate(LAYERS) for stage in level}


def _modules() -> dict[str, Path]:
    mods = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """Modules of the package imported by ``name`` anywhere (lazy imports in functions count too)."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")
                up = up[: len(up) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.add(full if full in mods else base)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m in mods and m != name}


def test_no_import_cycles():
    mods = _modules()
    graph = {n: _imports(n, p, mods) for n, p in mods.items()}
    # a parent package importing its own submodules (re-exports) is not a cycle through the parent's code
    state: dict[str, int] = {}
    cycles = []

    def visit(n, stack):
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cycles.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m, stack + [m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert not cycles, f"import cycles: {cycles}"


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG.parent)))
def test_module_size(path):
    assert len(path.read_text().splitlines()) <= MAX_LINES


def test_no_terminal_output_outside_the_cli():
    bad = []
    for name, path in _modules().items():
        if set(name.split(".")[1:2] + name.split(".")[-1:]) & CLI_LAYER:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                f = node.func
                if isinstance(f, ast.Name) and f.id == "print":
                    bad.append(f"{path.name}:{node.lineno}")
                if isinstance(f, ast.Attribute) and f.attr in ("echo", "secho") and \
                        isinstance(f.value, ast.Name) and f.value.id in ("typer", "click"):
                    bad.append(f"{path.name}:{node.lineno}")
    assert not bad, f"terminal output outside the CLI layer: {bad}"


def test_the_checks_can_fail(tmp_path, monkeypatch):
    """The cycle finder sees a real cycle (two modules importing each other)."""
    fake = tmp_path / "doa"
    fake.mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "a.py").write_text("from .b import x\n")
    (fake / "b.py").write_text("from .a import y\n")
    monkeypatch.setattr(sys.modules[__name__], "PKG", fake)
    mods = _modules()
    assert _imports("doa.a", fake / "a.py", mods) == {"doa.b"}
    assert _imports("doa.b", fake / "b.py", mods) == {"doa.a"}
    with pytest.raises(AssertionError, match="import cycles"):
        test_no_import_cycles()


def _layer_violations(mods: dict[str, Path]) -> list[str]:
    bad = []
    for name, path in sorted(mods.items()):
        parts = name.split(".")
        if len(parts) < 2 or parts[1] not in LEVEL:
            continue
        stage = parts[1]
        for dep in sorted(_imports(name, path, mods)):
            dparts = dep.split(".")
            if dep == "doa._version" or dparts[1:2] == [stage]:
                continue
            dstage = dparts[1] if len(dparts) > 1 else "doa"
            if dstage not in LEVEL or LEVEL[dstage] >= LEVEL[stage]:
                bad.append(f"{name} -> {dep}")
    return bad


def test_every_module_sits_in_a_stage():
    mods = _modules()
    outside = sorted(n for n in mods if n.count(".") >= 1 and n.split(".")[1] not in LEVEL
                     and n not in ("doa.__main__", "doa._version"))
    assert not outside, f"modules outside the declared stages: {outside}"
    top = sorted(p.name for p in PKG.glob("*.py"))
    assert len(top) <= 6, top


def test_stages_import_only_the_stages_below_them():
    bad = _layer_violations(_modules())
    assert not bad, f"layer violations (a stage importing its own level or above): {bad}"


def test_the_layer_check_can_fail(tmp_path, monkeypatch):
    """A lower stage importing a higher one, and two stages of one level importing each other, are caught."""
    fake = tmp_path / "doa"
    for stage in ("core", "plant", "sweep", "margin"):
        (fake / stage).mkdir(parents=True)
        (fake / stage / "__init__.py").write_text("")
    (fake / "__init__.py").write_text("")
    (fake / "core" / "a.py").write_text("def f():\n    from doa.plant.b import x\n")
    (fake / "plant" / "b.py").write_text("from doa.core.a import f\n")
    (fake / "sweep" / "c.py").write_text("from doa.margin import d\n")
    (fake / "margin" / "d.py").write_text("from doa.plant.b import f\n")
    monkeypatch.setattr(sys.modules[__name__], "PKG", fake)
    assert _layer_violations(_modules()) == ["doa.core.a -> doa.plant.b", "doa.sweep.c -> doa.margin.d"]


def _test_imports(tests: Path) -> set[str]:
    """Dotted names the tests import: ``import X``, ``from X import Y`` (X and X.Y), anywhere in a test
    (functions too), plus modules run in a subprocess (``-m X`` or ``import X`` inside a string)."""
    names: set[str] = set()
    for path in tests.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module)
                names.update(f"{node.module}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                names.update(re.findall(r"(?:-m|import)\s+(doa(?:\.\w+)*)", node.value))
    return names


def test_every_module_is_imported_by_a_test():
    """Each module of the package is imported by some test (by its dotted name, or run with ``-m``)."""
    imported = _test_imports(Path(__file__).resolve().parent)
    imported |= {m.rpartition(".")[0] for m in imported}  # a package is imported with any of its modules
    missing = [n for n in sorted(_modules()) if n not in ("doa", "doa.__main__", "doa._version")
               and n not in imported and not (n.endswith(".__main__") and n.rpartition(".")[0] in imported)]
    assert not missing, f"modules no test imports: {missing}"
