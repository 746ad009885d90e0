"""The layer rules of DESIGN.md, checked on the source (AST; nothing is imported).

Layers, lowest first — a module imports only from its own layer or below:

    floor (errors, constants, types, geometry, timing, resources)  →  radar  →  datasets  →  sim  →  model
      →  velocity  →  odometry  →  runner  →  eval  →  cli

``sim`` and ``datasets`` form one storey with ``datasets`` below ``sim``: the simulator writes roverd traces
through the datasets' channel writer, and no reader knows about the simulator.
Heavy dependencies stay behind their boundaries: gtsam only in ``odometry/``, evo only in ``eval/``, torch only
in ``model/``, ``velocity/network.py``, ``radar/spectrum_torch.py`` and ``sim/stream.py``. Imports inside
functions are allowed only for those heavy modules (torch, gtsam, evo, matplotlib, rosbags, and unrio modules
that import torch at their top), in CLI command bodies, and in the few places listed in ``ALLOWED_LOCAL``.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "unrio"

RANK = {"floor": 0, "radar": 1, "datasets": 2, "sim": 3, "model": 4, "velocity": 5, "odometry": 6, "runner": 7,
        "eval": 8, "cli": 9}
FLOOR = {"errors", "constants", "types", "geometry", "timing", "resources", "files", "__init__"}

HEAVY_WHERE = {  # third-party root → where it may be imported (package or module prefixes)
    "gtsam": ("unrio.odometry",),
    "evo": ("unrio.eval",),
    "torch": ("unrio.model", "unrio.velocity.network", "unrio.radar.spectrum_torch", "unrio.sim.stream"),
}
#: third-party roots that are imported lazily (cost or optional extra)
LAZY_OK = {"torch", "gtsam", "evo", "matplotlib", "rosbags", "safetensors"}
#: unrio modules whose import pulls torch in: importing them lazily is a heavy boundary
TORCH_MODULES = ("unrio.model", "unrio.velocity.network", "unrio.radar.spectrum_torch", "unrio.sim.stream")
#: function-level imports kept on purpose, (module, imported) → why
ALLOWED_LOCAL: dict[tuple[str, str], str] = {
    # written while this test was introduced, in modules other engineers were editing: each owner moves the
    # import to the top of the module and deletes the entry (test_allow_list_has_no_stale_entries insists)
}


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(SRC.rglob("*.py")):
        rel = p.relative_to(SRC.parent).with_suffix("")
        name = ".".join(rel.parts)
        out[name.removesuffix(".__init__")] = p
    return out


MODULES = _modules()


def layer(mod: str) -> str:
    parts = mod.split(".")
    if len(parts) == 1 or parts[1] in FLOOR:
        return "floor"
    return parts[1] if parts[1] in RANK else "floor" if parts[1] == "weights" else parts[1]


def _imports(path: Path):
    """``(imported module, lineno, in_function, type_checking_only)`` for every import in ``path``."""
    tree = ast.parse(path.read_text())
    mod = next(m for m, p in MODULES.items() if p == path)
    out = []

    def visit(node, in_func: bool, tc: bool):
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, ast.Import):
                for a in ch.names:
                    out.append((a.name, ch.lineno, in_func, tc))
            elif isinstance(ch, ast.ImportFrom):
                if ch.level:  # relative import
                    base = mod.split(".")[: len(mod.split(".")) - ch.level + (1 if path.name == "__init__.py" else 0)]
                    target = ".".join(base + ([ch.module] if ch.module else []))
                else:
                    target = ch.module or ""
                out.append((target, ch.lineno, in_func, tc))
            is_tc = isinstance(ch, ast.If) and "TYPE_CHECKING" in ast.unparse(ch.test)
            visit(ch, in_func or isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)), tc or is_tc)

    visit(tree, False, False)
    return out


EDGES = {m: _imports(p) for m, p in MODULES.items()}


def test_every_package_has_a_layer():
    unknown = {layer(m) for m in MODULES} - set(RANK)
    assert not unknown, f"packages without a layer in tests/test_layers.py: {sorted(unknown)}"


def test_no_upward_imports():
    bad = []
    for mod, edges in EDGES.items():
        for target, line, _, _ in edges:
            if target == "unrio" or target.startswith("unrio."):
                if RANK[layer(target)] > RANK[layer(mod)]:
                    bad.append(f"{mod}:{line} imports {target} ({layer(mod)} → {layer(target)})")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_package_cycles():
    graph = defaultdict(set)
    for mod, edges in EDGES.items():
        for target, _, _, _ in edges:
            if target.startswith("unrio.") and layer(target) != layer(mod):
                graph[layer(mod)].add(layer(target))
    # depth-first search for a back edge
    state: dict[str, int] = {}
    cycle: list[str] = []

    def dfs(n, path):
        state[n] = 1
        for m in graph[n]:
            if state.get(m) == 1:
                cycle.extend(path[path.index(m):] + [m] if m in path else [n, m])
                return True
            if state.get(m) is None and dfs(m, path + [m]):
                return True
        state[n] = 2
        return False

    for n in list(graph):
        if state.get(n) is None and dfs(n, [n]):
            break
    assert not cycle, f"package cycle: {' → '.join(cycle)}"


def test_no_module_import_cycles():
    """Module-level (top of file) imports between unrio modules form no cycle."""
    graph = {m: {t for t, _, f, tc in e if not f and not tc and t in MODULES and t != m} for m, e in EDGES.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    sccs: list[list[str]] = []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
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
                sccs.append(sorted(comp))

    for v in graph:
        if v not in index:
            strong(v)
    assert not sccs, f"module import cycles: {sccs}"


@pytest.mark.parametrize("lib", sorted(HEAVY_WHERE))
def test_heavy_dependencies_stay_behind_their_boundary(lib):
    bad = [f"{mod}:{line}" for mod, edges in EDGES.items() for t, line, _, _ in edges
           if t.split(".")[0] == lib and not mod.startswith(HEAVY_WHERE[lib])]
    assert not bad, f"{lib} imported outside {HEAVY_WHERE[lib]}: {bad}"


def _local_import_ok(mod: str, target: str) -> bool:
    if mod.startswith("unrio.cli."):
        return True  # CLI command bodies import lazily so --help stays fast
    if target.split(".")[0] in LAZY_OK:
        return True
    if target.startswith(TORCH_MODULES):
        return True
    return (mod, target) in ALLOWED_LOCAL


def local_imports() -> list[tuple[str, str, int]]:
    return [(mod, t, line) for mod, edges in EDGES.items() for t, line, f, _ in edges if f]


def test_function_level_imports_only_at_heavy_boundaries():
    bad = [f"{mod}:{line} imports {t} inside a function" for mod, t, line in local_imports()
           if not _local_import_ok(mod, t)]
    assert not bad, ("function-level imports outside the heavy boundaries and CLI bodies (move them to the top "
                     "or justify them in ALLOWED_LOCAL):\n" + "\n".join(bad))


def test_allow_list_has_no_stale_entries():
    used = {(mod, t) for mod, t, _ in local_imports()}
    stale = sorted(set(ALLOWED_LOCAL) - used)
    assert not stale, f"ALLOWED_LOCAL entries no longer needed: {stale}"
