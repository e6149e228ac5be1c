"""The package's shape: no import cycles, no module over 400 lines, terminal output only in the CLI layer."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "doa"
CLI_LAYER = {"cli", "bench", "__main__"}
MAX_LINES = 400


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
        if name.split(".")[-1] in CLI_LAYER:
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
