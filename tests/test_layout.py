"""The layout shows the pipeline: every lpvctrl import points down the layer list, lpvctrl never
imports sim, ``import lpvctrl, sim`` is cheap, and no library module picks a GL or plot backend."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the pipeline, bottom first: a module may import its own layer and the layers before it
LAYERS = ["atomic", "console", "model", "paper", "lmi", "certify", "synth", "netsim", "campaign", "app"]


def _layer(module: str) -> int:
    parts = module.split(".")
    assert parts[0] == "lpvctrl"
    if len(parts) == 1:
        return -1  # the package itself: only __version__ may be taken from it
    return LAYERS.index(parts[1])


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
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
    assert pkgs | {"atomic", "console"} == set(LAYERS), "a new lpvctrl subpackage needs a place in LAYERS (and the README)"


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
        tree = ast.parse(p.read_text())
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
