"""The package's import graph, read from the source with `ast`: no import circle (function-local
imports included, so a circle cannot hide inside a function); every module imports only its
own layer and those the layer table (`MAY_IMPORT`, ARCHITECTURE.md) lists under it, so `core`
never imports the methods, the bundle or the command line; and function-local imports only
where they are meant: heavy libraries (torch, matplotlib, onnx, ...) that light commands must
not pay for, and the command line's handlers (cli.py), which import what each command needs.

`python python/tests/test_import_graph.py [PACKAGE_DIR]` prints the measurements: module
count, the largest files and functions, the subpackages' dependencies, every circle and every
function-local import.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "faceret_train"
# third-party modules whose import costs seconds or hundreds of MB (measured: torch 4.6 s and
# 650 MB, onnxscript 3.9 s, onnx 2.1 s, matplotlib.pyplot 2.0 s, scipy.sparse 0.8 s): a
# command that does not use them must not import them, so they may be imported where used;
# bpy (Blender, about 2 s) exists only in the Blender venv that runs core/fbx_blender.py
HEAVY = {"torch", "onnx", "onnxruntime", "onnxscript", "matplotlib", "scipy", "PIL", "meshopt"}
HEAVY |= {"bpy"}
# modules that may import the package's own modules inside functions: the command handlers,
# so that `faceret-train tables` does not load the trainer's torch
LAZY_IMPORTERS = {"faceret_train.cli"}

# The layers, lowest first: each module (or package, with everything below it) belongs to the
# layer of its longest listed prefix; a module that matches none fails the test, so a new one
# must be placed here (and in ARCHITECTURE.md).
LAYERS: dict[str, tuple[str, ...]] = {
    "package": ("faceret_train",),  # the root package's own module: a docstring only
    "core": ("faceret_train.core",),
    "pictures": ("faceret_train.pictures",),
    "data": ("faceret_train.data",),
    "characters": ("faceret_train.characters",),
    "checkpoint": ("faceret_train.checkpoint",),
    "bundle": (
        "faceret_train.bundle",
        "faceret_train.bundle.format",
        "faceret_train.bundle.graph",
        "faceret_train.bundle.write",
        "faceret_train.bundle.read",
    ),
    "methods": ("faceret_train.methods",),
    "export": ("faceret_train.bundle.export", "faceret_train.bundle.evaluate"),
    "cli": (
        "faceret_train.cli",
        "faceret_train.__main__",
        "faceret_train.demo",
        "faceret_train.vectors",
    ),
}
# what each layer may import besides itself (and the root package)
MAY_IMPORT: dict[str, set[str]] = {
    "package": set(),
    "core": set(),
    "pictures": {"core"},
    "data": {"core"},
    "characters": {"core", "pictures"},
    "checkpoint": {"core", "data"},
    "bundle": {"core", "data"},
    "methods": {"core", "pictures", "data", "checkpoint", "bundle"},
    "export": {"core", "pictures", "data", "checkpoint", "bundle", "methods"},
    "cli": set(LAYERS) - {"cli"},
}


@dataclass
class Module:
    name: str
    path: Path
    is_package: bool
    lines: int
    tree: ast.Module
    imports: set[str] = field(default_factory=set)  # the package's modules it imports
    local_imports: list[tuple[int, str]] = field(default_factory=list)  # (line, module)


def module_name(root: Path, path: Path) -> tuple[str, bool]:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def load_modules(root: Path = PACKAGE_DIR) -> dict[str, Module]:
    out: dict[str, Module] = {}
    for path in sorted(root.rglob("*.py")):
        name, is_package = module_name(root, path)
        text = path.read_text()
        out[name] = Module(name, path, is_package, text.count("\n"), ast.parse(text, str(path)))
    for m in out.values():
        _collect_imports(m, out)
    return out


def _absolute(m: Module, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = m.name.split(".") if m.is_package else m.name.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(m: Module, node: ast.Import | ast.ImportFrom, modules: dict[str, Module]) -> list[str]:
    """The package's modules an import statement runs (the named module, or the submodules a
    `from X import name` names)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = _absolute(m, node)
        names = [base]
        names += [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
    found = []
    for name in names:
        while name and name not in modules:  # `import faceret_train.x.y` runs x.y
            name = name.rpartition(".")[0]
        if name:
            found.append(name)
    return found


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _top_level(tree: ast.Module) -> set[int]:
    """ids of the import statements that run when the module is imported (at the top, or in
    a top-level if/try), not those inside functions or classes."""
    ids: set[int] = set()
    stack: list[ast.stmt] = list(tree.body)
    while stack:
        s = stack.pop()
        if isinstance(s, ast.Import | ast.ImportFrom):
            ids.add(id(s))
        elif isinstance(s, ast.If | ast.Try):
            stack += s.body + s.orelse + getattr(s, "finalbody", [])
            for h in getattr(s, "handlers", []):
                stack += h.body
    return ids


def _collect_imports(m: Module, modules: dict[str, Module]) -> None:
    top = _top_level(m.tree)
    mine = set(_ancestors(m.name)) | {m.name}
    for node in ast.walk(m.tree):
        if not isinstance(node, ast.Import | ast.ImportFrom):
            continue
        if id(node) not in top:
            what = node.names[0].name if isinstance(node, ast.Import) else _absolute(m, node) or "."
            m.local_imports.append((node.lineno, what))
        for target in _targets(m, node, modules):
            # importing a.b.c also runs the packages a.b and a (those not already running)
            for t in [*_ancestors(target), target]:
                if t not in mine:
                    m.imports.add(t)


def cycles(modules: dict[str, Module]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(modules[v].imports):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(modules):
        if v not in index:
            visit(v)
    return found


def subpackage(name: str) -> str:
    """The first level below the package: `faceret_train.core.gltf` → `core`."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "(package)"


def package_edges(modules: dict[str, Module]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for m in modules.values():
        a = subpackage(m.name)
        for t in m.imports:
            b = subpackage(t)
            if a != b and b != "(package)":
                out.setdefault(a, set()).add(b)
    return out


def functions(modules: dict[str, Module]) -> list[tuple[int, str]]:
    """(lines, module:qualified name) of every function and method."""
    out: list[tuple[int, str]] = []

    def walk(node: ast.AST, prefix: str, mod: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = (child.end_lineno or child.lineno) - child.lineno + 1
                out.append((lines, f"{mod}:{prefix}{child.name}"))
                walk(child, f"{prefix}{child.name}.", mod)
            elif isinstance(child, ast.ClassDef):
                walk(child, f"{prefix}{child.name}.", mod)

    for m in modules.values():
        walk(m.tree, "", m.name)
    return sorted(out, reverse=True)


def disallowed_local_imports(modules: dict[str, Module]) -> list[str]:
    bad = []
    for m in modules.values():
        for line, what in m.local_imports:
            own = what == "faceret_train" or what.startswith("faceret_train.")
            if own and m.name in LAZY_IMPORTERS:
                continue
            if not own and what.split(".")[0] in HEAVY:
                continue
            bad.append(f"{m.path}:{line}: imports {what} inside a function")
    return bad


def layer_of(name: str) -> str | None:
    """The layer of a module: that of the longest prefix `LAYERS` lists for it."""
    best: tuple[int, str] | None = None
    for layer, prefixes in LAYERS.items():
        for prefix in prefixes:
            # the root package's entry is its own module, not everything below it
            below = prefix != "faceret_train" and name.startswith(prefix + ".")
            if name == prefix or below:
                if best is None or len(prefix) > best[0]:
                    best = (len(prefix), layer)
    return None if best is None else best[1]


def layer_violations(modules: dict[str, Module]) -> list[str]:
    """Every import (function-local ones included) of a layer the table does not allow, and
    every module of no layer."""
    bad = []
    for m in sorted(modules.values(), key=lambda m: m.name):
        mine = layer_of(m.name)
        if mine is None:
            bad.append(f"{m.name}: in no layer (add it to LAYERS)")
            continue
        for target in sorted(m.imports):
            theirs = layer_of(target)
            if theirs not in {mine, "package"} | MAY_IMPORT[mine]:
                bad.append(f"{m.name} ({mine}) imports {target} ({theirs})")
    return bad


# --------------------------------------------------------------------------- the tests


def test_the_package_has_no_import_circle() -> None:
    found = cycles(load_modules())
    assert not found, "import circles: " + "; ".join(" ↔ ".join(c) for c in found)


def test_each_layer_imports_only_the_layers_the_table_allows() -> None:
    bad = layer_violations(load_modules())
    assert not bad, "\n".join(bad)


def test_function_local_imports_are_only_heavy_libraries_or_command_handlers() -> None:
    bad = disallowed_local_imports(load_modules())
    assert not bad, "\n".join(bad)


def test_the_checker_sees_a_circle_hidden_in_a_function(tmp_path: Path) -> None:
    pkg = tmp_path / "faceret_train"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub.b import f\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..a import g\n    return g\n")
    (pkg / "c.py").write_text("import numpy\n")
    modules = load_modules(pkg)
    assert cycles(modules) == [["faceret_train.a", "faceret_train.sub.b"]]
    assert disallowed_local_imports(modules) == [
        f"{pkg / 'sub' / 'b.py'}:2: imports faceret_train.a inside a function"
    ]
    assert package_edges(modules) == {"a": {"sub"}, "sub": {"a"}}


def test_the_checker_sees_core_importing_a_method(tmp_path: Path) -> None:
    """A function-local import of the methods from core is refused; core importing core, and
    the command line importing anything, are not; a module of no layer is named."""
    pkg = tmp_path / "faceret_train"
    for sub in ("core", "methods"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "methods" / "fit.py").write_text("from ..core.mesh import Mesh\n")
    (pkg / "core" / "mesh.py").write_text("class Mesh:\n    pass\n")
    (pkg / "core" / "obj.py").write_text(
        "from .mesh import Mesh\n\ndef read():\n    from ..methods import fit\n    return fit\n"
    )
    (pkg / "cli.py").write_text("from .methods import fit\nfrom .core import obj\n")
    (pkg / "stray.py").write_text("")
    assert layer_violations(load_modules(pkg)) == [
        "faceret_train.core.obj (core) imports faceret_train.methods (methods)",
        "faceret_train.core.obj (core) imports faceret_train.methods.fit (methods)",
        "faceret_train.stray: in no layer (add it to LAYERS)",
    ]


# --------------------------------------------------------------------------- the report


def report(root: Path) -> None:
    modules = load_modules(root)
    files = sorted((m.lines, str(m.path.relative_to(root.parent))) for m in modules.values())
    print(f"{len(modules)} modules, {sum(n for n, _ in files)} lines")
    print("largest files:")
    for n, p in files[::-1][:8]:
        print(f"  {n:>5}  {p}")
    print("largest functions:")
    for n, f in functions(modules)[:10]:
        print(f"  {n:>5}  {f}")
    found = cycles(modules)
    print(f"import circles: {len(found)}")
    for c in found:
        print("  " + " ↔ ".join(c))
    print(f"layer violations: {len(layer_violations(modules))}")
    print("subpackage dependencies:")
    for a, bs in sorted(package_edges(modules).items()):
        print(f"  {a} → {', '.join(sorted(bs))}")
    local = [(m.name, line, w) for m in modules.values() for line, w in m.local_imports]
    own = [x for x in local if x[2].startswith("faceret_train")]
    print(f"function-local imports: {len(local)} ({len(own)} of the package's own modules)")
    for name, line, what in sorted(local):
        print(f"  {name}:{line}  {what}")


if __name__ == "__main__":
    report(Path(sys.argv[1]) if len(sys.argv) > 1 else PACKAGE_DIR)
