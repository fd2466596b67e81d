"""The layout shows the pipeline: every lpvctrl import points down the layer list, lpvctrl never
imports sim, ``import lpvctrl, sim`` is cheap, and no library module picks a GL or plot backend."""

import ast
import functools
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the pipeline, bottom first: a module may import its own layer and the layers before it
LAYERS = ["atomic", "console", "options", "model", "paper", "lmi", "certify", "synth", "netsim", "campaign", "app"]


def _layer(module: str) -> int:
    parts = module.split(".")
    assert parts[0] == "lpvctrl"
    if len(parts) == 1:
        return -1  # the package itself: only __version__ may be taken from it
    return LAYERS.index(parts[1])


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = _tree(path)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import (use lpvctrl.<layer>....)"
            out.append((node.lineno, node.module or ""))
    return out


def _library_modules():
    for p in sorted((ROOT / "lpvctrl").rglob("*.py")):
        rel = p.relative_to(ROOT).with_suffix("")
        if rel.parts == ("lpvctrl", "__init__") or rel.parts == ("lpvctrl", "__main__"):
            continue
        yield p, ".".join(rel.parts)


def test_every_layer_is_known():
    pkgs = {p.name for p in (ROOT / "lpvctrl").iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert pkgs | {"atomic", "console", "options"} == set(LAYERS), "a new lpvctrl subpackage needs a place in LAYERS (and the README)"


def test_imports_point_down_the_pipeline():
    bad = []
    for path, mod in _library_modules():
        own = _layer(mod)
        for line, target in _imports(path):
            if target == "sim" or target.startswith("sim."):
                bad.append(f"{mod}:{line} imports {target} (lpvctrl never imports sim)")
            elif target.startswith("lpvctrl"):
                if target == "lpvctrl":
                    bad.append(f"{mod}:{line} imports the lpvctrl package itself (import the layer's module)")
                elif _layer(target) > own:
                    bad.append(f"{mod}:{line} ({LAYERS[own]}) imports {target} ({LAYERS[_layer(target)]}), a later layer")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path):
    # the check above must be able to fail: an upward import in a throw-away module is found
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from lpvctrl.app.cli import main\n")
    assert [t for _, t in _imports(f)] == ["lpvctrl.app.cli"] and _layer("lpvctrl.app.cli") > _layer("lpvctrl.model.plant")


def test_import_is_lazy():
    code = ("import lpvctrl, sim, sys; "
            "print(' '.join(str(m in sys.modules) for m in ('cvxpy', 'mujoco', 'matplotlib')))")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "False"], out.stdout + out.stderr


def test_public_names_resolve():
    import lpvctrl

    missing = [n for n in lpvctrl.__all__ if not hasattr(lpvctrl, n)]
    assert not missing
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        lpvctrl.nonexistent  # noqa: B018


@pytest.mark.parametrize("pkg", ["lpvctrl", "sim"])
def test_no_library_module_picks_a_backend(pkg):
    # entry points (a module's `if __name__ == "__main__":` block or main()) may set MUJOCO_GL;
    # module level code and library functions may not, and nobody calls matplotlib.use
    bad = []
    for p in sorted((ROOT / pkg).rglob("*.py")):
        tree = _tree(p)
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                if node.func.attr == "use" and getattr(node.func.value, "id", "") == "matplotlib":
                    bad.append(f"{p}:{node.lineno} matplotlib.use")
        for node in tree.body:  # module level only: what runs at import
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                continue
            if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
                continue  # docstring
            if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test):
                continue  # the entry point
            if "MUJOCO_GL" in ast.unparse(node):
                bad.append(f"{p}:{node.lineno} sets MUJOCO_GL at import time")
    assert not bad, "\n".join(bad)


# ---------------------------------------------------------------------------------------------
# no import circle, no long function (issue 18)
#: import circles known to exist, each named, as the set of modules it may involve: none left
#: (the last, "sim registry <-> robots <-> engine", went with the engine floor of issue 18). The
#: list can only shrink: a circle outside every entry fails, and so does an entry no circle
#: touches any more (delete it then).
KNOWN_CIRCLES: dict[str, set[str]] = {}

#: functions known to be longer than MAX_FUNCTION_LINES, each named "path:qualified name"; the
#: same rule as KNOWN_CIRCLES: the list can only shrink
KNOWN_LONG_FUNCTIONS: set[str] = set()

MAX_FUNCTION_LINES = 150


def _tree(path: Path) -> ast.Module:
    """A file's syntax tree, parsed once per session for each text it has (the trees are only read)."""
    return _parse(path.read_text(), str(path))


@functools.lru_cache(maxsize=None)
def _parse(text: str, name: str) -> ast.Module:
    return ast.parse(text, name)


def _package_modules(pkg: str) -> dict[str, Path]:
    """{dotted module name: file} of every module of a package folder (``a/__init__.py`` is ``a``)."""
    out = {}
    for p in sorted((ROOT / pkg).rglob("*.py")):
        parts = p.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _resolve(name: str, modules) -> str | None:
    """The module an imported dotted name is: itself, or its longest prefix that is a module
    (``import a.b.f`` of a function f reads a.b); None outside the given modules."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in modules:
            return cand
    return None


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """{module: the modules it imports}, module-level and function-level imports alike, relative
    ones resolved; ``from a import b`` is the module a.b when that is one, else a."""
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(_tree(path)):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[:len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{a.name}" for a in node.names]
            for t in targets:
                r = _resolve(t, modules)
                if r is not None and r != mod:
                    graph[mod].add(r)
    return graph


def import_circles(graph: dict[str, set[str]]) -> dict[frozenset, list[str]]:
    """The circles of an import graph: {strongly connected component with more than one module
    (Tarjan): one cycle through it, a list of modules with the first repeated at the end}."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[set[str]] = []

    def visit(v: str) -> None:  # recursion depth <= number of modules (a few dozen)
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
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = {}
    for comp in comps:  # one cycle through the component's first module: a breadth-first walk back to it
        start = min(comp)
        prev = {start: None}
        queue = [start]
        end = None
        while queue and end is None:
            v = queue.pop(0)
            for w in sorted(graph[v] & comp):
                if w == start:
                    end = v
                    break
                if w not in prev:
                    prev[w] = v
                    queue.append(w)
        path = [end]
        while prev[path[-1]] is not None:
            path.append(prev[path[-1]])
        cycles[frozenset(comp)] = path[::-1] + [start]
    return cycles


def test_no_import_circle():
    found = {}
    for pkg in ("lpvctrl", "sim"):
        found.update(import_circles(import_graph(_package_modules(pkg))))
    bad = {comp: c for comp, c in found.items() if not any(comp <= allowed for allowed in KNOWN_CIRCLES.values())}
    stale = [name for name, allowed in KNOWN_CIRCLES.items() if not any(comp & allowed for comp in found)]
    assert not bad, "import circles (one cycle each, of the modules {...}):\n" + "\n".join(
        f"{' -> '.join(c)}   {{{', '.join(sorted(comp))}}}" for comp, c in bad.items())
    assert not stale, f"KNOWN_CIRCLES entries that no circle touches any more (remove them): {stale}"


def test_no_circle_is_allowed():
    # the allow-list ended empty: a circle anywhere, also inside sim/, fails test_no_import_circle
    assert KNOWN_CIRCLES == {}


def test_the_circle_checker_finds_a_planted_circle(tmp_path):
    # a throw-away package a <- b <- c <- a (module-level, function-level and relative imports), and d
    # importing a without a way back: the one circle is a, b, c, printed from a back to a
    pkg = tmp_path / "planted"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import planted.b\n")
    (pkg / "b.py").write_text("def f():\n    from planted.c import g\n")
    (pkg / "c.py").write_text("from . import a\ndef g():\n    pass\n")
    (pkg / "d.py").write_text("from planted import a\n")
    mods = {}
    for p in sorted(pkg.glob("*.py")):
        mods["planted" if p.stem == "__init__" else f"planted.{p.stem}"] = p
    graph = import_graph(mods)
    assert graph["planted.c"] == {"planted.a"} and graph["planted.d"] == {"planted.a"}
    circle = ["planted.a", "planted.b", "planted.c", "planted.a"]
    assert import_circles(graph) == {frozenset(circle): circle}
    (pkg / "c.py").write_text("def g():\n    pass\n")  # the circle broken: none found
    assert import_circles(import_graph(mods)) == {}


def _functions(pkg: str):
    """(name "path:Class.function", lines) of every function and method of a package, nested ones too."""
    for p in sorted((ROOT / pkg).rglob("*.py")):
        rel = p.relative_to(ROOT).as_posix()

        def walk(node, prefix):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    yield f"{rel}:{prefix}{child.name}", child.end_lineno - child.lineno + 1
                    yield from walk(child, f"{prefix}{child.name}.")
                elif isinstance(child, ast.ClassDef):
                    yield from walk(child, f"{prefix}{child.name}.")
                else:
                    yield from walk(child, prefix)

        yield from walk(_tree(p), "")


def test_no_function_is_longer_than_150_lines():
    long = {name: n for pkg in ("lpvctrl", "sim") for name, n in _functions(pkg) if n > MAX_FUNCTION_LINES}
    bad = {name: n for name, n in long.items() if name not in KNOWN_LONG_FUNCTIONS}
    stale = sorted(KNOWN_LONG_FUNCTIONS - set(long))
    assert not bad, f"functions over {MAX_FUNCTION_LINES} lines (split them): {bad}"
    assert not stale, f"KNOWN_LONG_FUNCTIONS entries no longer over {MAX_FUNCTION_LINES} lines (remove them): {stale}"


def test_the_length_checker_counts_a_long_function(tmp_path, monkeypatch):
    pkg = tmp_path / "planted"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    (pkg / "m.py").write_text(f"class C:\n    def short(self):\n        pass\n\n\ndef long():\n{body}\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert dict(_functions("planted")) == {"planted/m.py:C.short": 2, "planted/m.py:long": MAX_FUNCTION_LINES + 1}


# ---------------------------------------------------------------------------------------------
# sim/ as dm_control shapes it (issue 18): an engine floor that names no robot, the registry above
# it, the robots on the floor and the registry's base, the entry points on top
#: the engine floor: the loop, the LPV fitting helpers, the view, scenes, exchange, envelope,
#: metrics, the video's plot panel, the rerun recording and the entry points' small helpers
SIM_FLOOR = {"sim._cli", "sim.envelope", "sim.exchange", "sim.loop", "sim.lpvfit", "sim.metrics", "sim.panel",
             "sim.recording", "sim.scenes", "sim.view"}
#: the registry: the package (it imports every robot module) and its base (the Robot contract and
#: the registry's dict, which the robot modules import)
SIM_REGISTRY = {"sim.robots", "sim.robots.base"}
#: the entry points on top (python -m sim.<module>, the demo, the campaign engine, the environments)
SIM_ENTRY_POINTS = {"sim", "sim.campaign", "sim.closedloop", "sim.compare", "sim.demo", "sim.fidelity", "sim.render",
                    "sim.model_error", "sim.certified",
                    "sim.envs", "sim.envs._consensus", "sim.envs.consensus_v0", "sim.envs.evaluate", "sim.envs.ids",
                    "sim.envs.registration"}


def sim_groups(modules) -> dict[str, str]:
    """{module: "floor" | "registry" | "robot" | "entry"} of sim's modules; a module in no group is
    "unknown" (a new module must be given its place here)."""
    out = {}
    for m in modules:
        if m in SIM_FLOOR:
            out[m] = "floor"
        elif m in SIM_REGISTRY:
            out[m] = "registry"
        elif m.startswith("sim.robots."):
            out[m] = "robot"
        elif m in SIM_ENTRY_POINTS:
            out[m] = "entry"
        else:
            out[m] = "unknown"
    return out


#: which groups a module of each group may import
SIM_MAY_IMPORT = {"floor": {"floor"}, "robot": {"floor", "robot", "base"}, "registry": {"floor", "robot", "base"},
                  "entry": {"floor", "robot", "base", "registry", "entry"}}


def sim_layer_violations(graph: dict[str, set[str]], groups: dict[str, str]) -> list[str]:
    """Imports that break the floor / registry / robots / entry points order (the registry's base
    counts as "base" for the robots: they may import it, not the package that imports them)."""
    bad = []
    for mod, targets in sorted(graph.items()):
        g = groups[mod]
        for t in sorted(targets):
            tg = "base" if t == "sim.robots.base" else groups[t]
            if tg not in SIM_MAY_IMPORT[g]:
                bad.append(f"{mod} ({g}) imports {t} ({tg})")
    return bad


def private_imports(path: Path) -> list[str]:
    """Names starting with an underscore (or modules with such a part) that a file imports from
    the sim package: ``from sim.x import _y``, ``from .._cli import f``."""
    bad = []
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            mod = node.module or ""
            if not node.level and not mod.startswith("sim"):
                continue  # another package's private names are its business
            parts = [p for p in mod.split(".") if p]
            bad += [f"{path.name}:{node.lineno} from {'.' * node.level}{mod} import {a.name}" for a in node.names
                    if a.name.startswith("_") or any(p.startswith("_") for p in parts)]
        elif isinstance(node, ast.Import):
            bad += [f"{path.name}:{node.lineno} import {a.name}" for a in node.names
                    if a.name.startswith("sim") and any(p.startswith("_") for p in a.name.split("."))]
    return bad


def test_sim_floor_registry_robots_entry_points():
    mods = _package_modules("sim")
    groups = sim_groups(mods)
    unknown = sorted(m for m, g in groups.items() if g == "unknown")
    assert not unknown, f"sim modules without a place in the layout (SIM_FLOOR / SIM_ENTRY_POINTS): {unknown}"
    bad = sim_layer_violations(import_graph(mods), groups)
    assert not bad, "imports against sim's layout (floor <- robots <- registry <- entry points):\n" + "\n".join(bad)


def test_robots_import_no_private_name():
    bad = [b for m, p in _package_modules("sim").items() if m.startswith("sim.robots.") for b in private_imports(p)]
    assert not bad, "robot modules importing private names:\n" + "\n".join(bad)


def test_the_sim_layout_checker_sees_wrong_imports(tmp_path):
    # a floor module that asks the registry, a robot that imports an entry point and the registry
    # package, a robot that imports a private helper: each found; the allowed imports are not
    graph = {"sim.loop": {"sim.robots", "sim.scenes"}, "sim.scenes": set(), "sim.robots": {"sim.robots.a"},
             "sim.robots.base": {"sim.scenes"}, "sim.robots.a": {"sim.robots.base", "sim.render", "sim.robots"},
             "sim.render": {"sim.loop", "sim.robots"}}
    groups = sim_groups(graph)
    assert groups["sim.robots.a"] == "robot" and groups["sim.render"] == "entry"
    assert sim_layer_violations(graph, groups) == [
        "sim.loop (floor) imports sim.robots (registry)", "sim.robots.a (robot) imports sim.render (entry)",
        "sim.robots.a (robot) imports sim.robots (registry)"]
    f = tmp_path / "r.py"
    f.write_text("from __future__ import annotations\nfrom ..lpvfit import rel, _zoh\nfrom .._cli import x\n"
                 "from numpy import _core\nimport sim._cli\n")
    assert [b.split(" ", 1)[1] for b in private_imports(f)] == [
        "from ..lpvfit import _zoh", "from .._cli import x", "import sim._cli"]


def test_the_suites_longest_first_order_names_existing_files(request):
    """tests/conftest.py's LONGEST_FIRST (the order xdist hands the files out) names test files
    that exist, and puts them first in this session's collection."""
    from conftest import LONGEST_FIRST

    here = Path(__file__).parent
    missing = [name for name in LONGEST_FIRST if not (here / name).is_file()]
    assert not missing, f"LONGEST_FIRST names files that do not exist: {missing}"
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    assert getattr(request.config.option, "loadscopereorder", False) is False  # (no option without xdist)
    seen = list(dict.fromkeys(it.path.name for it in request.session.items))
    ranked = [name for name in seen if name in LONGEST_FIRST]
    assert ranked == [name for name in LONGEST_FIRST if name in seen]
    assert seen[:len(ranked)] == ranked
