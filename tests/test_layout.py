"""The house rules of the package layout (docs/architecture.md): no import cycle in
python/tme, no private name imported by another module of the library, and no
module far above 600 lines. Read from the source with ``ast``, nothing imported.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "tme"
#: "About 600 lines": a module that grows past this is two modules.
MAX_LINES = 650


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module imported, names taken from it) for every import of a file, at any
    depth (a function-level import is an edge too)."""
    mod = module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names if a.name.startswith("tme")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            elif (node.module or "").startswith("tme"):
                target = node.module or ""
            else:
                continue
            out.append((target, [a.name for a in node.names]))
    return out


def graph() -> dict[str, set[str]]:
    """Module -> library modules it imports (``from . import x`` counts as x)."""
    mods = modules()
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        for target, names in imports(path):
            for name in names or [""]:
                sub = f"{target}.{name}" if name else target
                dest = sub if sub in mods else target
                if dest in mods and dest != mod:
                    edges[mod].add(dest)
    return edges


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges[m]):
            # A package's __init__ importing its own modules is not a cycle (a
            # module importing its package's __init__ still is).
            if n.startswith(m + "."):
                continue
            if state.get(n) == 1:
                return [*stack[stack.index(n) :], n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_rules_can_see_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    assert "tme.io" in graph()["tme.loading"]


def test_no_import_cycle_in_the_package():
    assert find_cycle(graph()) is None


def test_no_private_name_imported_across_modules():
    found = []
    for mod, path in modules().items():
        for target, names in imports(path):
            for name in [target.rpartition(".")[2], *names]:
                private = name.startswith("_") and not name.startswith("__")
                if private and name != "_core":
                    found.append(f"{mod} imports {name} from {target}")
    assert found == []


def test_only_entry_points_import_the_command_line():
    # the command line is the last layer: the library and its experiments sit
    # below it, and only the ``__main__`` entry points call into it
    found = [
        f"{mod} imports {dest}"
        for mod, targets in graph().items()
        for dest in targets
        if (dest == "tme.cli" or dest.startswith("tme.cli."))
        and not (mod == "tme.cli" or mod.startswith("tme.cli."))
        and not mod.endswith("__main__")
    ]
    assert found == []


@pytest.mark.parametrize("name", sorted(modules()))
def test_no_module_far_above_600_lines(name):
    if name == "tme._core":  # pragma: no cover - the stub is a .pyi
        return
    n_lines = len(modules()[name].read_text().splitlines())
    assert n_lines <= MAX_LINES, f"{name} has {n_lines} lines"
