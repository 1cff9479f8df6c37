"""The imports of vinebench run one way: no module imports, even inside a function, a module of a
layer above its own, and no modules import each other round a cycle.

The layers, lowest first, by the part of the module name after `vinebench.`; a module may import
its own layer and those below."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = {"vinebench": ROOT / "benchmark", "vinebench.methods": ROOT / "methods",
           "vinebench.protocols": ROOT / "protocols"}
LAYERS = [
    # what every layer uses: errors, files, hashes, progress, the sparse engine
    {"", "errors", "tempdirs", "atomic", "paths", "locks", "progress", "interrupts", "hashing",
     "sites", "preprocess", "checkpoints", "cache", "shards", "provenance", "arguments", "nn"},
    {"data"},                                          # dataset stores
    {"eval", "protocols", "results", "record_numbers", "record_lock", "record_files", "top1_file"},  # records
    {"synth", "methods", "registry"},                  # the simulator; methods and their registry
    {"train", "realism"},                              # what trains methods; what measures stores
    {"record", "embedding"},                           # a run's record and its descriptors
    {"interop", "runner", "suite", "regression", "report", "options"},
    {"bench"},
    {"commands"},
    {"cli", "__main__"},
]
LAYER = {room: i for i, rooms in enumerate(LAYERS) for room in rooms}


def _modules() -> dict[str, Path]:
    found = {}
    for package, folder in FOLDERS.items():
        for path in folder.rglob("*.py"):
            parts = [p for p in path.relative_to(folder).with_suffix("").parts if p != "__init__"]
            if package == "vinebench" and parts and parts[0] in ("methods", "protocols"):
                continue
            found[".".join([package, *parts])] = path
    return found


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's vinebench imports, wherever in the module they are."""
    out = {}
    for name, path in modules.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                wanted = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                wanted = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules
                          else node.module for a in node.names]
            else:
                continue
            for target in wanted:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target not in (name, "vinebench"):
                    targets.add(target)
        out[name] = targets
    return out


def _room(module: str) -> str:
    return module.split(".")[1] if "." in module else ""


MODULES = _modules()
IMPORTS = _imports(MODULES)


def test_every_module_has_a_layer():
    assert sorted({_room(m) for m in MODULES} - set(LAYER)) == []


def test_no_module_imports_a_layer_above_its_own():
    upward = sorted(f"{m} imports {t}" for m, targets in IMPORTS.items() for t in targets
                    if LAYER[_room(t)] > LAYER[_room(m)])
    assert upward == []


def test_no_modules_import_each_other_round_a_cycle():
    cycles = []
    for start in sorted(IMPORTS):
        seen, path = set(), []

        def visit(module: str) -> None:
            if module == start and path:
                cycles.append(" -> ".join([start, *path]))
                return
            if module in seen:
                return
            seen.add(module)
            for target in sorted(IMPORTS.get(module, ())):
                path.append(target)
                visit(target)
                path.pop()

        visit(start)
    assert cycles[:3] == []


@pytest.mark.parametrize("imports, found", [
    ({"vinebench.a": {"vinebench.b"}, "vinebench.b": {"vinebench.a"}}, True),
    ({"vinebench.a": {"vinebench.b"}, "vinebench.b": set()}, False),
])
def test_the_cycle_walk_finds_a_cycle(monkeypatch, imports, found):
    monkeypatch.setattr(__import__(__name__), "IMPORTS", imports)
    with pytest.raises(AssertionError) if found else _nothing():
        test_no_modules_import_each_other_round_a_cycle()


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
