"""The shape of the code (issue 21): no import cycles, no reach-ins to private names, bounded lengths.

A walk over the AST of every module in ``vinemap/`` and ``scripts/``; nothing is imported or run.

* **Cycles.** Module ``A`` depends on module ``B`` when ``A`` imports ``B`` (or a name from it) anywhere:
  at module level or inside a function, both count.  Importing ``vinemap.x.y`` also depends on the package
  ``vinemap.x`` (Python runs its ``__init__`` first).  ``scripts/NAME.py`` is the module ``scripts.NAME``
  and depends on the scripts it imports by bare name (they put ``scripts/`` on ``sys.path``).  The graph of
  these modules must have no cycle.
* **Private names.** ``from M import _name`` where ``M`` is another module of vinemap or scripts (a private
  submodule imported from its package, ``from . import _astar``, is allowed: a package may keep private
  modules).  ``import M as _alias`` and ``from M import name as _alias`` are fine: the name imported is public.
* **Lengths.** No module over ``MAX_MODULE_LINES`` lines, no function or method over ``MAX_FUNCTION_LINES``
  (decorators and docstring included, from ``def`` to its last line).

The allow-lists below are today's known violations in modules this refactor has not reached yet.  They may
only shrink: an entry that no longer fails is an error too, so whoever fixes one removes it here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 100

#: modules over MAX_MODULE_LINES lines (not yet split)
LONG_MODULES = {
    "vinemap.io.mapfile",  # 1078: metadata, writing and reading in one module
    "vinemap.pipeline",
    "vinemap.rows",
}

#: functions over MAX_FUNCTION_LINES lines, as "module:qualified.name"
LONG_FUNCTIONS = {
    "vinemap._cli_segment:build",
    "vinemap._cli_segment:evaluate",
    "vinemap._dense:rbf_band",
    "vinemap.io.model:load_model",
    "vinemap.pipeline:build_map",
    "vinemap.rows:detect_rows",
    "vinemap.rows:score_rows",
}

#: "importer -> module:_name" imports of private names
PRIVATE_IMPORTS = {
    "vinemap._cli_segment -> vinemap.pipeline:_resamples",
    "vinemap.blocks -> vinemap.pipeline:_occupancy",
    "vinemap.pipeline -> vinemap.blocks:_trim",
    "vinemap.pipeline -> vinemap.io.atomic:_missing_folders",
    "vinemap.pipeline -> vinemap.io.atomic:_read_yaml",
    "vinemap.pipeline -> vinemap.io.atomic:_remove_empty_folders",
}

#: import cycles, each as the sorted tuple of its modules (a strongly connected component)
CYCLES = {
    ("vinemap.blocks", "vinemap.pipeline"),  # blocks runs pipeline's occupancy stage, pipeline maps blocks
    ("vinemap.io.atomic", "vinemap.io.mapfile"),  # write_map -> write_map_set; atomic reads YAML back
    ("vinemap.io.image", "vinemap.photometric"),
    ("scripts.map_eval", "scripts.train_default_models"),
}


# --------------------------------------------------------------------------- the walk
def _module_files() -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / "vinemap").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    for path in sorted((ROOT / "scripts").glob("*.py")):
        out[f"scripts.{path.stem}"] = path
    return out


MODULES = _module_files()
TREES = {name: ast.parse(path.read_text(), filename=str(path)) for name, path in MODULES.items()}


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _resolve(importer: str, module: str | None, level: int) -> str | None:
    """The absolute name of ``from <level dots><module> import ...`` in ``importer``."""
    if level == 0:
        if importer.startswith("scripts.") and module is not None and f"scripts.{module}" in MODULES:
            return f"scripts.{module}"
        return module
    base = importer.split(".")
    if not _is_package(importer):
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _known(name: str) -> str | None:
    """The module of ours that ``name`` is, or lies in (``vinemap.plan.plan`` -> ``vinemap.plan``)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _with_parents(name: str) -> list[str]:
    """A module and the packages above it, which importing it runs first."""
    parts = name.split(".")
    return [m for m in (".".join(parts[:k]) for k in range(1, len(parts) + 1)) if m in MODULES and m != name] + [name]


def imports(name: str):
    """(target module, imported names or None, line) for every import statement of a module of ours."""
    for node in ast.walk(TREES[name]):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = _known(_resolve(name, alias.name, 0) or "")
                if target:
                    yield target, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(name, node.module, node.level)
            if base is None:
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in MODULES:  # `from . import x`: the submodule x
                    yield sub, None, node.lineno
                elif _known(base):
                    yield _known(base), alias.name, node.lineno


def dependency_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {name: set() for name in MODULES}
    for name in MODULES:
        for target, _, _ in imports(name):
            for dep in _with_parents(target):
                if dep != name and not name.startswith(dep + "."):  # a package's own modules run inside it
                    graph[name].add(dep)
    return graph


def cycles(graph: dict[str, set[str]]) -> set[tuple[str, ...]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: set[tuple[str, ...]] = set()

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.add(tuple(sorted(comp)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def private_imports() -> set[str]:
    found = set()
    for name in MODULES:
        for target, imported, line in imports(name):
            if imported and imported.startswith("_") and not imported.startswith("__") and target != name:
                found.add(f"{name} -> {target}:{imported}")
    return found


def long_functions() -> dict[str, int]:
    found = {}
    for name, tree in TREES.items():
        def walk(node, prefix):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    qual = f"{prefix}{child.name}"
                    if not isinstance(child, ast.ClassDef):
                        first = min([child.lineno] + [d.lineno for d in child.decorator_list])
                        n = child.end_lineno - first + 1
                        if n > MAX_FUNCTION_LINES:
                            found[f"{name}:{qual}"] = n
                    walk(child, qual + ".")
                else:
                    walk(child, prefix)

        walk(tree, "")
    return found


def long_modules() -> dict[str, int]:
    return {name: n for name, path in MODULES.items()
            if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES}


# --------------------------------------------------------------------------- the rules
def _check(found, allowed, what):
    new = sorted(set(found) - set(allowed))
    fixed = sorted(set(allowed) - set(found))
    assert not new, f"new {what}: {new}"
    assert not fixed, f"fixed {what} still allow-listed (remove them from tests/test_structure.py): {fixed}"


def test_the_walk_sees_the_package():
    assert "vinemap.cli" in MODULES and "scripts.make_api_docs" in MODULES
    graph = dependency_graph()
    assert "vinemap.errors" in graph["vinemap.cli"] or any("vinemap.errors" in graph[m] for m in graph)
    # a function-level import counts: testing imports the checks inside its function
    assert any(d.startswith("vinemap.plan") for d in graph["vinemap.testing"])


def test_no_import_cycles():
    _check(cycles(dependency_graph()), CYCLES, "import cycles")


def test_no_imports_of_private_names_across_modules():
    _check(private_imports(), PRIVATE_IMPORTS, "imports of private names")


def test_no_function_over_the_limit():
    _check(long_functions(), LONG_FUNCTIONS, f"functions over {MAX_FUNCTION_LINES} lines")


def test_no_module_over_the_limit():
    _check(long_modules(), LONG_MODULES, f"modules over {MAX_MODULE_LINES} lines")


@pytest.mark.parametrize("module", ["vinemap.grid", "vinemap.io.mapfile", "vinemap.io.vector"])
def test_nothing_in_io_or_the_grid_core_imports_the_planners(module):
    deps = dependency_graph()[module] if module in MODULES else set()
    assert not {d for d in deps if d == "vinemap.plan" or d.startswith("vinemap.planning")}, deps
