"""The import-graph contract vfi_drake is held to.

1. Layers (``[tool.importlinter]`` in pyproject.toml, checked by import-linter):
   ``vfi_drake.runs > vfi_drake.robot > vfi_drake.control > vfi_drake.constraints > vfi_drake.core``;
   a module imports only from its own layer and the layers below it, directly or through a chain.
   ``vfi_drake/__init__.py`` (the flat public API) may import from every layer.
2. No import cycle between any two modules of vfi_drake (grimp's module graph, which includes
   function-local and ``TYPE_CHECKING`` imports).
3. No module of vfi_drake is longer than ``MAX_MODULE_LINES`` lines.
4. No underscore (private) name is imported from another module of the project, in vfi_drake/ or
   tests/ (AST check of ``from m import _x``, ``import m._x`` and ``from m._x import y``).
5. A numba kernel cached on disk (``@njit(cache=True)``) calls no compiled function imported from
   another module (numba's cache follows the kernel's own file only).

None of these checks imports vfi_drake: they read the source, so they also run (and report) while
the package does not import.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "vfi_drake"
PACKAGE_DIR = REPO / PACKAGE
TESTS_DIR = REPO / "tests"
MAX_MODULE_LINES = 500

LINT_IMPORTS = (
    "import sys\n"
    "from importlinter.cli import lint_imports_command\n"
    "sys.exit(lint_imports_command(prog_name='lint-imports'))\n"
)


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _module_name(path: Path) -> str:
    """Dotted name of a source file under the repository (tests/x.py -> ``x``, as pytest imports it)."""
    rel = path.relative_to(TESTS_DIR if path.is_relative_to(TESTS_DIR) else REPO).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _package_of(path: Path) -> str:
    name = _module_name(path)
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    spec = importlib.util.find_spec(PACKAGE)
    locations = [Path(p).resolve() for p in (spec.submodule_search_locations or [])] if spec else []
    assert PACKAGE_DIR.resolve() in locations, (
        f"{PACKAGE} resolves to {locations}, not to this checkout's {PACKAGE_DIR}: run pytest from {REPO}"
    )
    return grimp.build_graph(PACKAGE, include_external_packages=False, cache_dir=None)


def test_layers_contract() -> None:
    """import-linter's layers contract from pyproject.toml (prints every illegal import chain)."""
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1", "TERM": "dumb"}
    res = subprocess.run(
        [sys.executable, "-c", LINT_IMPORTS, str(REPO / "pyproject.toml"), "--no-cache", "--no-logo"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=300,
    )
    report, exit_code = (res.stdout + res.stderr).strip(), res.returncode
    assert exit_code == 0, f"import-linter: layers contract broken or not checkable (exit {exit_code}):\n{report}"


def _strongly_connected_components(nodes: list[str], edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative; components in discovery order, members sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            for nxt in successors:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(edges[nxt]))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    components.append(sorted(component))
    return components


def _edge_label(graph: grimp.ImportGraph, runtime: grimp.ImportGraph, importer: str, imported: str) -> str:
    details = graph.get_import_details(importer=importer, imported=imported)
    lines = ", ".join(f"l.{d['line_number']}" for d in details)
    only_typing = not runtime.direct_import_exists(importer=importer, imported=imported)
    return f"{importer} -> {imported} ({lines}{'; TYPE_CHECKING only' if only_typing else ''})"


def test_no_import_cycles(graph: grimp.ImportGraph) -> None:
    """Every strongly connected component of the module import graph is a single module."""
    runtime = grimp.build_graph(PACKAGE, include_external_packages=False, exclude_type_checking_imports=True,
                                cache_dir=None)
    nodes = sorted(graph.modules)
    edges = {m: set(graph.find_modules_directly_imported_by(m)) - {m} for m in nodes}
    cycles = [c for c in _strongly_connected_components(nodes, edges) if len(c) > 1]
    messages = []
    for component in cycles:
        members = set(component)
        lines = [f"cycle among {len(component)} modules: {', '.join(component)}"]
        # Each import inside the component closes a cycle; show it with the chain back to its importer.
        for importer in component:
            for imported in sorted(edges[importer] & members):
                back = graph.find_shortest_chain(importer=imported, imported=importer)
                lines.append(f"  {_edge_label(graph, runtime, importer, imported)}; back: {' -> '.join(back)}")
        messages.append("\n".join(lines))
    assert not cycles, "import cycles between modules:\n" + "\n".join(messages)


def test_module_length() -> None:
    long = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_MODULE_LINES:
            long[str(path.relative_to(REPO))] = n
    assert not long, f"modules over {MAX_MODULE_LINES} lines:\n" + "\n".join(
        f"  {name}: {n} lines" for name, n in sorted(long.items(), key=lambda kv: -kv[1]))


def _project_modules() -> set[str]:
    """Top-level names the project's own modules are imported by: vfi_drake and tests' helpers."""
    return {PACKAGE} | {p.stem for p in TESTS_DIR.glob("*.py")}


def _private_imports(path: Path, own_roots: set[str]) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = _module_name(path)
    found = []

    def ours(module: str) -> bool:
        return module.split(".")[0] in own_roots

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if ours(alias.name) and any(_is_private(p) for p in alias.name.split(".")):
                    found.append(f"l.{node.lineno}: import {alias.name}")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package_of(path).split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if not ours(module) or module == here:
                continue
            if any(_is_private(p) for p in module.split(".")):
                found.append(f"l.{node.lineno}: from {module} import {', '.join(a.name for a in node.names)}")
                continue
            private = [a.name for a in node.names if _is_private(a.name)]
            if private:
                found.append(f"l.{node.lineno}: from {module} import {', '.join(private)}")
    return found


def test_no_private_names_imported_across_modules() -> None:
    own_roots = _project_modules()
    offenders = {}
    for path in sorted([*PACKAGE_DIR.rglob("*.py"), *TESTS_DIR.rglob("*.py")]):
        found = _private_imports(path, own_roots)
        if found:
            offenders[str(path.relative_to(REPO))] = found
    assert not offenders, "private names imported from another module (make them public or stop importing them):\n" + \
        "\n".join(f"  {name} {line}" for name, lines in offenders.items() for line in lines)


def _cached_kernels(tree: ast.Module) -> dict[str, ast.FunctionDef]:
    """Top-level functions decorated ``@njit(cache=True)`` (or ``@numba.njit(cache=True)``)."""
    out = {}
    for node in tree.body:
        if not isinstance(node, ast.FunctionDef):
            continue
        for dec in node.decorator_list:
            if isinstance(dec, ast.Call) and getattr(dec.func, "id", getattr(dec.func, "attr", None)) in ("njit", "jit") \
                    and any(k.arg == "cache" and getattr(k.value, "value", False) is True for k in dec.keywords):
                out[node.name] = node
    return out


def test_cached_kernels_call_no_kernel_of_another_module() -> None:
    """numba keys a cached kernel's machine code on its own source file only: a compiled function it
    calls from another file is baked in, and an edit there leaves the cache (and the results) stale
    until this file changes too. So a cached kernel calls only kernels of its own module."""
    trees = {_module_name(p): ast.parse(p.read_text(encoding="utf-8")) for p in sorted(PACKAGE_DIR.rglob("*.py"))}
    jitted = {}  # module -> names of every jitted function it defines (cached or not)
    for m, t in trees.items():
        jitted[m] = {n.name for n in t.body if isinstance(n, ast.FunctionDef) and any(
            getattr(getattr(d, "func", d), "id", getattr(getattr(d, "func", d), "attr", None)) in ("njit", "jit")
            for d in n.decorator_list)}
    assert any(_cached_kernels(t) for t in trees.values()), "no cached kernel found: the check has nothing to check"
    offenders = []
    for m, t in trees.items():
        foreign = {}
        for node in ast.walk(t):
            if isinstance(node, ast.ImportFrom) and node.module in jitted and node.module != m:
                for a in node.names:
                    if a.name in jitted[node.module]:
                        foreign[a.asname or a.name] = f"{node.module}.{a.name}"
        for name, fn in _cached_kernels(t).items():
            for n in ast.walk(fn):
                if isinstance(n, ast.Name) and n.id in foreign:
                    offenders.append(f"{m}.{name} calls {foreign[n.id]}")
    assert not offenders, "cached kernels calling another module's kernel:\n  " + "\n  ".join(sorted(set(offenders)))
