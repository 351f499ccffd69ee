"""The package's shape, read from the code's own imports: one-way layers, no cycles, small rooms.

The layers, from the bottom (see the README's architecture section):

0. ``errors``: the one exception hierarchy;
1. ``arrays``, ``compiled``, ``jsonio``, ``options``: read-only arrays, generated C kernels, JSON
   output, option types;
2. ``robot``: the URDF model and its symbolic dynamics;
3. ``motors``, ``operator``, ``planner``: siblings, none imports another;
4. ``net``: the wire schema carries the planner's and the operator's values;
5. ``teleop``: the client core;
6. ``sim``: the simulated robot, and the lock-step simulator that drives the client;
7. ``experiment``; 8. ``services``; 9. ``benchmarks``; 10. ``cli``.

A module may import its own part and the parts of lower layers, never a sibling or a part above.
Every import counts, also one inside a function: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "throwopt"

LAYERS: dict[str, int] = {
    "throwopt.errors": 0,
    "throwopt.arrays": 1,
    "throwopt.compiled": 1,
    "throwopt.jsonio": 1,
    "throwopt.options": 1,
    "throwopt.threads": 1,
    "throwopt.robot": 2,
    "throwopt.motors": 3,
    "throwopt.operator": 3,
    "throwopt.planner": 3,
    "throwopt.net": 4,
    "throwopt.teleop": 5,
    "throwopt.sim": 6,
    "throwopt.experiment": 7,
    "throwopt.services": 8,
    "throwopt.benchmarks": 9,
    "throwopt.cli": 10,
}

MAX_MODULE_LINES = 600
MAX_CLASS_LINES = 400


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def _imports(name: str, path: Path, source: str | None = None) -> set[str]:
    """Every throwopt module ``name`` (at ``path``, or with the text ``source``) imports: ``from a
    import b`` counts ``a.b`` when that is a module, else ``a``."""
    modules = _modules()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    text = path.read_text() if source is None else source
    for node in ast.walk(ast.parse(text, filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module or ""
            targets = [
                f"{origin}.{alias.name}" if f"{origin}.{alias.name}" in modules else origin
                for alias in node.names
            ]
        else:
            continue
        found.update(t for t in targets if t.split(".")[0] == "throwopt" and t != name)
    return found


def _part(name: str) -> str | None:
    for part in sorted(LAYERS, key=len, reverse=True):
        if name == part or name.startswith(part + "."):
            return part
    return None


def test_every_module_belongs_to_a_layer() -> None:
    loose = [name for name in _modules() if name != "throwopt" and _part(name) is None]
    assert not loose, f"modules in no layer (add them to LAYERS or move them): {loose}"


def test_imports_run_one_way() -> None:
    wrong = []
    for name, path in _modules().items():
        here = _part(name)
        if here is None:  # the package root re-exports the model: it sits above everything
            continue
        for target in sorted(_imports(name, path)):
            there = _part(target)
            if there is None or there == here:
                continue
            if LAYERS[there] >= LAYERS[here]:
                wrong.append(
                    f"{name} ({here}, layer {LAYERS[here]}) imports {target} "
                    f"({there}, layer {LAYERS[there]})"
                )
    assert not wrong, "imports against the layers:\n" + "\n".join(wrong)


def test_no_import_cycle() -> None:
    modules = _modules()
    graph = {
        name: sorted(t for t in _imports(name, path) if t in modules)
        for name, path in modules.items()
    }
    # a package imports its own modules to re-export them; a module importing its package's
    # __init__ would then close a loop, and is counted like any other edge
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for succ in graph[node]:
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for name in graph:
        if name not in index:
            visit(name)
    assert not cycles, f"import cycles: {cycles}"


def test_the_checker_sees_an_import_against_the_layers() -> None:
    # the reader of imports itself: a lazy import inside a function is found and resolved to its
    # module, and the layer check names it
    source = "def f():\n    from throwopt.teleop import client\n    import throwopt.errors\n"
    found = _imports("throwopt.robot.model", PACKAGE / "robot" / "model.py", source)
    assert found == {"throwopt.teleop.client", "throwopt.errors"}
    assert LAYERS[_part("throwopt.teleop.client") or ""] > LAYERS["throwopt.robot"]


@pytest.mark.parametrize(
    "path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT))
)
def test_small_rooms(path: Path) -> None:
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, (
        f"{path.relative_to(ROOT)} has {lines} lines (at most {MAX_MODULE_LINES}): split it where "
        "the nouns change"
    )
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ClassDef):
            size = node.end_lineno - node.lineno + 1 if node.end_lineno else 0
            assert size <= MAX_CLASS_LINES, (
                f"{path.relative_to(ROOT)}: class {node.name} has {size} lines "
                f"(at most {MAX_CLASS_LINES})"
            )
