"""The layers of docs/architecture.md hold: every module of ``uavswarm``, ``agents`` and
``scenarios`` is read with ``ast`` (nothing is imported), its imports of the project's modules
(function-local ones too) are checked against the page's table (no import of a layer above or
beside its own's "may import"), the import graph has no circle, no private name crosses a
module, ``scenarios`` imports locally only optional dependencies, and no module is an alias of
another."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("uavswarm", "agents", "scenarios")
DOC = REPO / "docs" / "architecture.md"
OPTIONAL = ("ray", "matplotlib", "torch.utils.tensorboard", "scenarios.sweep_tune",
            "stable_baselines3", "torchrl", "tensordict", "tianshou")
"""What ``scenarios`` may import inside a function (docs/architecture.md, "Other rules")."""
ALIAS_ALLOWED = ("uavswarm.uavswarm_v0",)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))}
TREES = {name: ast.parse(path.read_text(), str(path)) for name, path in MODULES.items()}


def resolve(importer: str, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` reads from (relative levels resolved)."""
    if not node.level:
        return node.module or ""
    package = importer if MODULES[importer].name == "__init__.py" else importer.rsplit(".", 1)[0]
    base = package.split(".")
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(name: str) -> list[tuple[str, ast.stmt, bool]]:
    """``(imported module, node, function-local)`` for every import in module ``name``; a
    ``from package import submodule`` counts as an import of the submodule."""
    out = []

    def visit(node: ast.AST, local: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                out.extend((a.name, child, local) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.module != "__future__":
                src = resolve(name, child)
                for a in child.names:
                    sub = f"{src}.{a.name}"
                    out.append((sub if sub in MODULES else src, child, local))
            visit(child, inner)

    visit(TREES[name], False)
    return out


def project(target: str) -> str | None:
    """The project module ``target`` is (or lies in), None for a third-party one."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def layers() -> tuple[list[str], dict[str, str], dict[str, set[str]]]:
    """The table of docs/architecture.md: the layers in order, ``{module name: layer}``, and
    ``{layer: the layers it may import}``."""
    section = DOC.read_text().split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| ") and "---" not in ln][1:]
    order, where, allowed = [], {}, {}
    for row in rows:
        layer, mods, _, may = (c.strip() for c in row.strip("|").split("|"))
        order.append(layer)
        where.update({m: layer for m in re.findall(r"`([\w.]+)`", mods)})
        allowed[layer] = set(order) if may == "every layer" else \
            {m.strip() for m in may.split(",") if m.strip() not in ("—", "")}
    return order, where, allowed


ORDER, WHERE, ALLOWED = layers()


def layer_of(module: str) -> str | None:
    """The layer of the most specific table entry that is ``module`` or a package above it."""
    hits = [m for m in WHERE if module == m or module.startswith(m + ".")]
    return WHERE[max(hits, key=len)] if hits else None


def test_the_table_is_read_and_names_only_real_modules():
    assert ORDER[0] == "world" and ORDER[-1] == "face" and len(ORDER) >= 5
    assert all(m in MODULES for m in WHERE), sorted(set(WHERE) - set(MODULES))
    assert all(may <= set(ORDER) for may in ALLOWED.values()), ALLOWED


def test_every_module_has_a_layer():
    unplaced = [m for m in MODULES if layer_of(m) is None and imports(m)]
    assert not unplaced, f"add these modules to docs/architecture.md's table: {unplaced}"


def upward_imports() -> list[str]:
    """Every import of a module of a layer that the importer's layer may not import."""
    bad = []
    for name in MODULES:
        own = layer_of(name)
        for target, node, _ in imports(name):
            mod = project(target)
            if mod is None or mod == name:
                continue
            theirs = layer_of(mod)
            if theirs != own and theirs not in ALLOWED[own]:
                bad.append(f"{MODULES[name].relative_to(REPO)}:{node.lineno} ({own}) imports "
                           f"{mod} ({theirs})")
    return bad


def circles() -> list[list[str]]:
    """The import circles found by a depth-first walk of the project's import graph."""
    graph = {name: sorted({m for t, _, _ in imports(name) if (m := project(t)) and m != name})
             for name in MODULES}
    state: dict[str, int] = {}
    found: list[list[str]] = []

    def walk(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                found.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                walk(nxt, [*path, nxt])
        state[node] = 2

    for name in graph:
        if name not in state:
            walk(name, [name])
    return found


def test_no_import_goes_up_or_sideways():
    bad = upward_imports()
    assert not bad, "\n".join(bad)


def test_no_import_circle():
    found = circles()
    assert not found, "\n".join(" -> ".join(c) for c in found)


def test_no_private_name_crosses_a_module():
    bad = []
    for name in MODULES:
        for target, node, _ in imports(name):
            if not isinstance(node, ast.ImportFrom) or project(target) is None:
                continue
            for a in node.names:
                private = a.name.startswith("_")
                own_module = f"{resolve(name, node)}.{a.name}" in MODULES and \
                    resolve(name, node) == name.rpartition(".")[0]
                if private and not own_module:
                    bad.append(f"{MODULES[name].relative_to(REPO)}:{node.lineno} imports "
                               f"{a.name} from {resolve(name, node)}")
    assert not bad, "\n".join(bad)


def test_scenarios_imports_locally_only_optional_dependencies():
    bad = [f"{MODULES[name].relative_to(REPO)}:{node.lineno} imports {target} in a function"
           for name in MODULES if name.startswith("scenarios")
           for target, node, local in imports(name)
           if local and not any(target == o or target.startswith(o + ".") for o in OPTIONAL)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", [m for m in MODULES if MODULES[m].name != "__init__.py"])
def test_no_alias_module(name):
    """A module whose top level is only imports (besides its docstring and ``__all__``)
    re-exports another's names: an alias, unless it is one PettingZoo's convention asks for."""
    body = [n for n in TREES[name].body
            if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))
            and not (isinstance(n, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets))]
    only_imports = body and all(isinstance(n, (ast.Import, ast.ImportFrom)) for n in body)
    assert not only_imports or name in ALIAS_ALLOWED, f"{name} only re-exports"


def test_the_checks_see_a_bad_import(monkeypatch):
    """The checks are not blind: a world module importing the face is an upward import and,
    the face importing the world, a circle."""
    tree = ast.parse("def f():\n    from scenarios.cli import main\n    return main\n")
    monkeypatch.setitem(TREES, "uavswarm.tasks", tree)
    assert any(b.startswith("uavswarm/tasks.py:2 (world) imports scenarios.cli (face)")
               for b in upward_imports())
    assert any("uavswarm.tasks" in c and "scenarios.cli" in c for c in circles())
