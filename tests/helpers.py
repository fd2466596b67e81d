"""Small helpers shared by test files (imported as ``helpers``: pytest puts tests/ on sys.path)."""

import numpy as np

from lpvctrl.model.controller import Controller


def zero_controller(plant) -> Controller:
    """u = 0 for ``plant`` (the controller state decays on its own, Ma = -I): a run that only the
    physics moves."""
    shapes = {"Ma": (plant.n, plant.n), "Mb": (plant.n, plant.n), "Ba": (plant.n, plant.ny),
              "Ca": (plant.nu, plant.n), "Cb": (plant.nu, plant.n), "Da": (plant.nu, plant.ny)}
    g = {k: np.zeros((plant.s + 1, *sh)) for k, sh in shapes.items()}
    g["Ma"][0] = -np.eye(plant.n)
    return Controller(plant.name, tuple(plant.params), plant.box.lower, plant.box.upper, g)


def logged_job(kind: str, name: str, cache: str, out: str = "", quick: bool = False):
    """A stand-in for sim.demo's job runner (spawned workers import it from here): appends
    "start NAME" and "end NAME" lines to ``out`` (a file), sleeps 0.3 s, fails for kind "fail";
    returns (wall, CPU, result) as the real one does."""
    import time

    with open(out, "a") as f:
        f.write(f"start {name}\n")
    time.sleep(0.3)
    if kind == "fail":
        raise RuntimeError(f"job {name} fails")
    with open(out, "a") as f:
        f.write(f"end {name}\n")
    return 0.3, 0.0, f"result {name}"


def load_file_module(path, name: str):
    """The module in the file ``path`` (a script that is not a package's, e.g. docs/gen_pages.py or a
    bench), imported under ``name``."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
