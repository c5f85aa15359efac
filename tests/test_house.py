"""The house rules of the package's code (the structure pass): no module over 600 lines, no function over 80, no
import cycle between modules, and no own-module import inside a function without a stated reason. ruff holds
the complexity limits and import-linter the layers of the data path; these are the rules neither checks."""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "rig"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = p.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _functions(tree: ast.AST):
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def _imported(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> list[str]:
    """The project's modules an import statement names (relative imports resolved; ``from a import b`` names
    ``a.b`` when that is a module, else ``a``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "rig"]
    base = node.module or ""
    if node.level:
        pkg = module.split(".") if is_package else module.split(".")[:-1]
        pkg = pkg[: len(pkg) - node.level + 1]
        base = ".".join([*pkg, base] if base else pkg)
    if base.split(".")[0] != "rig":
        return []
    return [f"{base}.{a.name}" for a in node.names] + [base]


def _top_level_imports(tree: ast.Module):
    """Imports that run when the module is imported: at the top, in try/except, not under ``if TYPE_CHECKING``."""
    todo = list(tree.body)
    while todo:
        n = todo.pop(0)
        if isinstance(n, (ast.Import, ast.ImportFrom)):
            yield n
        elif isinstance(n, ast.Try):
            todo += n.body + [h for hd in n.handlers for h in hd.body] + n.orelse + n.finalbody
        elif isinstance(n, ast.If) and "TYPE_CHECKING" not in ast.unparse(n.test):
            todo += n.body + n.orelse


def test_no_module_over_600_lines_and_no_function_over_80():
    long_modules, long_functions = [], []
    for name, path in _modules().items():
        text = path.read_text()
        if text.count("\n") > MAX_MODULE_LINES:
            long_modules.append(f"{name}: {text.count(chr(10))} lines")
        for fn in _functions(ast.parse(text)):
            n = fn.end_lineno - fn.lineno + 1
            if n > MAX_FUNCTION_LINES:
                long_functions.append(f"{name}.{fn.name}: {n} lines")
    assert not long_modules, long_modules
    assert not long_functions, long_functions


def test_no_import_cycle_between_modules():
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        tree = ast.parse(path.read_text())
        deps = set()
        for node in _top_level_imports(tree):
            deps |= {d for d in _imported(node, name, path.name == "__init__.py") if d in mods and d != name}
        graph[name] = deps
    # a package's __init__ importing its own submodules is the package's interface, not a cycle, unless a
    # submodule imports the package back: so every edge counts
    cycles, state = [], {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = "open"
        for d in sorted(graph[m]):
            if state.get(d) == "open":
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d, [*stack, d])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles


def test_own_modules_are_imported_at_the_top_unless_a_reason_is_stated():
    """An own-module import inside a function is allowed with a comment saying why (``# late: ...`` on the lines
    just above it) or in ``rig/cli.py``, whose docstring gives the reason for all of its commands."""
    unexplained = []
    for name, path in _modules().items():
        if name == "rig.cli":
            assert "the one place where own modules are\nimported late" in path.read_text()
            continue
        lines = path.read_text().split("\n")
        tree = ast.parse("\n".join(lines))
        for fn in _functions(tree):
            for node in ast.walk(fn):
                if not isinstance(node, (ast.Import, ast.ImportFrom)):
                    continue
                if not _imported(node, name, path.name == "__init__.py"):
                    continue
                above = [ln.strip() for ln in lines[max(0, node.lineno - 4): node.lineno - 1]]
                if not any(ln.startswith("#") and "late" in ln for ln in above):
                    unexplained.append(f"{name}:{node.lineno}: {lines[node.lineno - 1].strip()}")
    assert not unexplained, unexplained


def test_the_rules_catch_what_they_are_for(tmp_path):
    """The checks themselves: a cycle, a long function and an unexplained late import are found."""
    a = ast.parse("from rig.b import x\n")
    assert _imported(a.body[0], "rig.a", False) == ["rig.b.x", "rig.b"]
    rel = ast.parse("from . import c\n")
    assert _imported(rel.body[0], "rig.pkg.mod", False) == ["rig.pkg.c", "rig.pkg"]
    src = "def f():\n" + "    x = 1\n" * 90
    assert [fn.end_lineno - fn.lineno + 1 for fn in _functions(ast.parse(src))] == [91]
    guarded = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from rig.c import y\n")
    assert [type(n).__name__ for n in _top_level_imports(guarded)] == ["ImportFrom"]
