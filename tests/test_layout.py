"""The layout of src/ktrl: no import circle, no import inside a function, and the state formats
known only to formats/ (each format alone in its folder, the registry naming them)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"


def _module(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """(ktrl modules imported at module level, ktrl modules imported inside a function or class)."""
    top, inner = set(), set()
    tree = ast.parse(path.read_text())
    nested = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.ClassDef))
              for n in ast.walk(f) if n is not f}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("ktrl"):
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.startswith("ktrl")]
        else:
            continue
        (inner if id(node) in nested else top).update(names)
    return top, inner


def _modules(folder: Path) -> dict[str, Path]:
    return {_module(p): p for p in folder.rglob("*.py")} if folder == SRC else \
        {str(p.relative_to(ROOT)): p for p in folder.rglob("*.py")}


def test_no_module_imports_inside_a_function():
    files = {**_modules(SRC), **_modules(ROOT / "stages")}
    inner = {name: sorted(_imports(p)[1]) for name, p in files.items()}
    assert {k: v for k, v in inner.items() if v} == {}


def test_the_import_graph_of_src_has_no_circle():
    mods = _modules(SRC)
    graph = {name: {m for m in _imports(p)[0] if m in mods} for name, p in mods.items()}
    # A submodule's import runs its package's __init__ first: count that edge too.
    for name in mods:
        parent = name.rpartition(".")[0]
        if parent in mods:
            graph[name].add(parent)
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, path: list[str]) -> bool:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle.extend(path[path.index(nxt):] + [node, nxt] if nxt in path else [node, nxt])
                return True
            if nxt not in state and visit(nxt, path + [node]):
                return True
        state[node] = 2
        return False

    assert not any(visit(m, []) for m in sorted(mods) if m not in state), " -> ".join(cycle)


def test_only_formats_know_which_formats_exist():
    """Outside formats/, code reaches a format through formats.base and formats.registry; inside,
    no format imports another, and only the registry imports them all."""
    formats = ("ktrl.formats.frames", "ktrl.formats.vectors")
    files = {**_modules(SRC), **_modules(ROOT / "stages")}
    for name, path in files.items():
        top, _ = _imports(path)
        own = next((f for f in formats if name.startswith(f)), None)
        reached = {f for f in formats for m in top if m == f or m.startswith(f + ".")}
        if name == "ktrl.formats.registry":
            assert reached == set(formats)
        elif own is not None:
            assert reached <= {own}, (name, reached)
        else:
            assert reached == set(), (name, reached)


# The layers of src/ktrl (docs/architecture.md), lowest first. A module imports from its own
# layer and the layers below it; the formats build on plumbing and the kernel alone; a command (a
# module run as `python -m ktrl.<name>`) sits above the library, which never imports one.
PLUMBING = {"ktrl", "ktrl.errors", "ktrl.io", "ktrl.checkpoint", "ktrl.cli", "ktrl.config", "ktrl.imports",
            "ktrl.modelio", "ktrl.images", "ktrl.tables", "ktrl.progress", "ktrl.runtime", "ktrl.resources",
            "ktrl.unit_range", "ktrl.seeds"}
KERNEL = {"ktrl.envs", "ktrl.play", "ktrl.env_model_fit"}  # the environments' protocol, play, F_S's fit
COMMANDS = {"ktrl.angle_landscape", "ktrl.benchmark", "ktrl.diagnose", "ktrl.g_t_check", "ktrl.identity_fit",
            "ktrl.movie", "ktrl.presets", "ktrl.report", "ktrl.stage_times", "ktrl.sweep", "ktrl.zero_shot"}
LAYERS = ("plumbing", "kernel", "formats", "method", "commands")


def _layer(name: str) -> str:
    if name in PLUMBING:
        return "plumbing"
    if name in KERNEL:
        return "kernel"
    if name == "ktrl.formats" or name.startswith("ktrl.formats."):
        return "formats"
    return "commands" if name in COMMANDS else "method"


def test_each_layer_imports_only_from_its_own_and_the_layers_below():
    mods = _modules(SRC)
    upward = {}
    for name, path in mods.items():
        rank = LAYERS.index(_layer(name))
        above = sorted(m for m in _imports(path)[0] if m in mods and LAYERS.index(_layer(m)) > rank)
        if above:
            upward[f"{name} ({_layer(name)})"] = [f"{m} ({_layer(m)})" for m in above]
    assert upward == {}


def test_the_commands_are_the_modules_run_as_programs():
    """A module with a `__main__` block is a command, and every command has one."""
    mains = {name for name, path in _modules(SRC).items() if 'if __name__ == "__main__":' in path.read_text()}
    assert mains == COMMANDS


def test_no_code_outside_the_formats_names_a_format():
    """Outside formats/, what a state is gets asked of the registry's format (its declarations and
    hooks), never decided by comparing a format's or a game id's spelling."""
    names = {"frames", "vectors"}
    files = {**_modules(SRC), **_modules(ROOT / "stages")}
    found = {}
    for name, path in files.items():
        if name.startswith("ktrl.formats"):
            continue
        tree = ast.parse(path.read_text())
        hits = sorted({n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
                       and isinstance(n.value, str) and (n.value in names or n.value.startswith("-v"))})
        if hits:
            found[name] = hits
    assert found == {}
