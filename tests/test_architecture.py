"""The package's shape: no import cycle (imports inside functions count too), structures built on the
kernel layer only, and a registry that lists every structure."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import spacetrees as st

SRC = Path(st.__file__).resolve().parent
PKG = "spacetrees"
#: Folders that hold one structure each; they may import only from these house modules and themselves.
STRUCTURE_FOLDERS = ("brute", "bvh", "grid", "octree", "kdtree", "bsp")
HOUSE = ("_kernels", "_config", "_validate", "accel")
#: What a structure needs beyond the house modules (none: the BSP painter is the package ``painter``).
EXTRA = {}


def _module_name(path):
    rel = path.relative_to(SRC).with_suffix("")
    parts = [PKG, *rel.parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules():
    return {_module_name(p): p for p in SRC.rglob("*.py")}


def _resolve(module, is_package, node):
    """Absolute module names imported by an ``Import``/``ImportFrom`` node of ``module``."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level:
        base = base[: len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
    else:
        prefix = node.module or ""
    # ``from . import x`` imports the submodule ``x`` when there is one (the parent package is not
    # counted: it is always imported before any of its modules)
    subs = [f"{prefix}.{a.name}" for a in node.names]
    known = _modules()
    return [s for s in subs if s in known] or [prefix]


def import_graph():
    """Edges ``module -> module`` among the package's own modules, from every import statement
    (at module level and inside functions alike)."""
    mods = _modules()
    graph = {m: set() for m in mods}
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in _resolve(mod, path.name == "__init__.py", node):
                    if target in mods and target != mod:
                        graph[mod].add(target)
    return graph


def _cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    cycles = _cycles(import_graph())
    assert not cycles, f"import cycles among the package's modules: {cycles}"


def test_the_cycle_finder_finds_cycles():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("folder", STRUCTURE_FOLDERS)
def test_structures_import_the_kernel_layer_only(folder):
    allowed = tuple(f"{PKG}.{m}" for m in HOUSE + EXTRA.get(folder, ())) + (f"{PKG}.{folder}",)
    bad = set()
    for mod, targets in import_graph().items():
        if mod == f"{PKG}.{folder}" or mod.startswith(f"{PKG}.{folder}."):
            bad |= {t for t in targets if t != PKG and not any(t == a or t.startswith(a + ".") for a in allowed)}
    assert not bad, f"{folder} imports {sorted(bad)}; structures import only {HOUSE} and themselves"


def test_registry_lists_every_structure():
    names = st.structures()
    assert names[0] == "brute" and "bvh" in names
    for name in names:
        cls = st.accel.structure_class(name)
        assert cls.NAME == name
        assert st.accel.RAY_QUERIES <= cls.CAPABILITIES
    assert st.structures("paint") == ["bsp"]
    with pytest.raises(ValueError, match="unknown structure"):
        st.accel.structure_class("nope")
