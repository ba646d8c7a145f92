"""Issue 23: the shape of the package, read from its source with `ast` (nothing is imported).

- no import circle between ldt's modules, counting imports inside functions (a lazy import hides a circle
  from Python's import machinery, not from a reader);
- no function over MAX_FUNCTION lines and no file under ldt/ over MAX_FILE lines;
- verbs are leaves: no module imports a verb module (`ldt/cli/main.py:VERBS`; the CLI loads them by name).

PENDING lists what the files still being reworked hold today (by path, `path::function`, or `circle:` with the
modules of the circle): allowed, but never larger than the recorded size. Shrink an entry when its code
shrinks and delete it once it is within the limits; nothing else gets an exception.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = REPO_ROOT / "ldt"
MAX_FUNCTION = 60
MAX_FILE = 450
MAX_VERB = 110  # the issue asks ~100: a verb is its flags and one call

PENDING: dict[str, int] = {}

# verb modules still imported by the files being reworked (importer -> verb): never more
PENDING_VERB_IMPORTS: set[tuple[str, str]] = set()


def _modules() -> dict[str, Path]:
    mods = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        mods[".".join(parts)] = path
    return mods


def _owner(name: str, mods: dict[str, Path]) -> str | None:
    """The ldt module a dotted import name lands in (`ldt.hub.ids.parse_id` -> `ldt.hub.ids`)."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(source: str, mod: str, is_package: bool, mods: dict) -> set[str]:
    """The ldt modules that `source` (module `mod`) imports, at module level and inside functions."""
    package = mod if is_package else mod.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: `from . import x`, `from ..hub import ids`
                parent = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(parent + ([base] if base else []))
            # `from ldt import runs` imports the module ldt.core.runs; `from ldt.env.factory import FPS` imports ldt.env.factory
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
        else:
            continue
        for name in names:
            target = _owner(name, mods) if name.split(".")[0] == "ldt" else None
            if target and target != mod:
                found.add(target)
                found.update(_packages_run(target, mod, mods))
    return found


def _packages_run(target: str, importer: str, mods: dict) -> set[str]:
    """The package `__init__` modules that importing `target` runs (its ancestors, below `ldt` itself), but not
    the importer's own packages, which are already running when it imports anything."""
    parts = target.split(".")
    ancestors = {".".join(parts[:i]) for i in range(2, len(parts))}
    own = {".".join(importer.split(".")[:i]) for i in range(1, len(importer.split(".")) + 1)}
    return {a for a in ancestors if a in mods and a not in own}


def import_graph() -> dict[str, set[str]]:
    """module -> the ldt modules it imports anywhere in its source."""
    mods = _modules()
    return {mod: imports_of(path.read_text(), mod, path.name == "__init__.py", mods) for mod, path in mods.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _cycle_path(component: list[str], graph: dict[str, set[str]]) -> str:
    """One concrete loop inside a component, for the failure message: a -> b -> ... -> a."""
    members = set(component)
    start = component[0]
    path, seen = [start], {start}
    while True:
        nxt = sorted(graph[path[-1]] & members)
        back = [n for n in nxt if n == start]
        if back and len(path) > 1:
            return " -> ".join(path + [start])
        fresh = [n for n in nxt if n not in seen]
        if not fresh:  # no simple continuation: name the component's edges instead
            return "; ".join(f"{m} -> {sorted(graph[m] & members)}" for m in component)
        path.append(fresh[0])
        seen.add(fresh[0])


def _check(key: str, size: int, limit: int, unit: str, problems: list[str]) -> None:
    allowed = PENDING.get(key)
    if allowed is not None:
        if size > allowed:
            problems.append(f"{key}: {size} {unit}, above its PENDING size {allowed}")
        return
    if size > limit:
        problems.append(f"{key}: {size} {unit} (limit {limit})")


def test_no_import_circle():
    graph = import_graph()
    problems = []
    for component in circles(graph):
        key = "circle: " + " ".join(component)
        _check(key, len(component), 1, "modules", problems)
        if key not in PENDING:
            problems[-1] += f"\n    {_cycle_path(component, graph)}"
    assert not problems, "import circles:\n" + "\n".join(problems)


def test_functions_and_files_within_limits():
    problems = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(REPO_ROOT).as_posix()
        source = path.read_text()
        _check(rel, len(source.splitlines()), MAX_FILE, "lines", problems)
        for node in ast.walk(ast.parse(source, rel)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                _check(f"{rel}::{node.name}", node.end_lineno - node.lineno + 1, MAX_FUNCTION, "lines", problems)
    assert not problems, "past the size limits:\n" + "\n".join(problems)


def _verb_modules() -> set[str]:
    """The modules of `ldt/cli/main.py:VERBS`, read from its source (the verb -> (module, help) table)."""
    tree = ast.parse((PACKAGE / "cli" / "main.py").read_text())
    table = next(n.value for n in tree.body if isinstance(n, ast.AnnAssign) and getattr(n.target, "id", "") == "VERBS")
    return {ast.literal_eval(v)[0] for v in table.values}


def test_verbs_are_leaves():
    graph = import_graph()
    verbs = _verb_modules()
    found = {(m, d) for m, deps in graph.items() for d in deps & verbs}
    assert len(verbs) >= 15 and "ldt.cli.collect" in verbs
    new = sorted(found - PENDING_VERB_IMPORTS)
    assert not new, "modules importing a verb (move the name they need down a layer):\n" + "\n".join(
        f"  {m} -> {d}" for m, d in new)
    outside = sorted(v for v in verbs if not v.startswith("ldt.cli."))
    assert not outside, f"verb modules outside ldt/cli/: {outside}"
    long = {v: n for v in verbs if (n := len((REPO_ROOT / (v.replace(".", "/") + ".py")).read_text().splitlines()))
            > MAX_VERB}
    assert not long, f"verb modules over {MAX_VERB} lines (move the work a layer down): {long}"
    stale = sorted(PENDING_VERB_IMPORTS - found)
    assert not stale, f"stale PENDING_VERB_IMPORTS (delete them): {stale}"


def test_pending_entries_still_exist():
    """A PENDING entry whose file, function or circle is gone (or renamed) is stale: delete it."""
    graph = import_graph()
    live = {"circle: " + " ".join(c) for c in circles(graph)}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(REPO_ROOT).as_posix()
        live.add(rel)
        live.update(f"{rel}::{n.name}" for n in ast.walk(ast.parse(path.read_text()))
                    if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))
    assert not sorted(set(PENDING) - live), f"stale PENDING entries: {sorted(set(PENDING) - live)}"


def test_the_checker_sees_function_level_imports_and_circles():
    """The graph reader itself: a lazy import inside a function is an edge, and a two-module loop is found."""
    mods = {"ldt": 0, "ldt.a": 0, "ldt.b": 0, "ldt.hub": 0, "ldt.hub.ids": 0}
    source = "from ldt import b\ndef f():\n    from ldt.hub.ids import parse_id\n    from ..a import x\n"
    assert imports_of(source, "ldt.cli.pull", False, mods) == {"ldt.a", "ldt.b", "ldt.hub", "ldt.hub.ids"}
    assert imports_of("def f():\n    import ldt.a.y\n", "ldt.b", False, mods) == {"ldt.a"}
    assert circles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    assert _cycle_path(["a", "b"], {"a": {"b"}, "b": {"a"}}) == "a -> b -> a"


def test_a_package_init_that_re_exports_is_part_of_the_graph():
    """`ldt.p.config` imported by `ldt.q` also runs `ldt/p/__init__.py`: an `__init__` that eagerly imports a module
    which imports `ldt.q` back closes a circle that a module-only reading would miss."""
    mods = {"ldt": 0, "ldt.p": 0, "ldt.p.config": 0, "ldt.p.training": 0, "ldt.q": 0}
    graph = {"ldt.p": imports_of("from ldt.p.training import train\n", "ldt.p", True, mods),
             "ldt.p.training": imports_of("import ldt.q\n", "ldt.p.training", False, mods),
             "ldt.q": imports_of("from ldt.p.config import X\n", "ldt.q", False, mods),
             "ldt.p.config": set(), "ldt": set()}
    assert graph["ldt.q"] == {"ldt.p.config", "ldt.p"}
    assert graph["ldt.p.training"] == {"ldt.q"}  # its own package is already running: no edge back to it
    assert circles(graph) == [["ldt.p", "ldt.p.training", "ldt.q"]]
