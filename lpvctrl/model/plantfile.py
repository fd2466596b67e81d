"""Reading plant files (TOML, format ``lpvctrl-plant/1``); see ``examples/unicycle.toml``."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from lpvctrl.model.patterns import PatternFamily, circulant
from lpvctrl.model.plant import PART_KEYS, Delay, ParameterBox, Plant

__all__ = ["load_plant", "plant_from_dict", "EXAMPLES", "example_path"]

FORMAT = "lpvctrl-plant/1"
EXAMPLES = ("unicycle", "vtol", "unicycle_physical", "vtol_physical")


def example_path(name: str) -> Path:
    """Path of a shipped example plant file ("unicycle" or "vtol")."""
    if name not in EXAMPLES:
        raise ValueError(f"plant: unknown example {name!r}; expected one of {list(EXAMPLES)} or a path to a .toml file")
    return Path(str(resources.files("lpvctrl") / "examples" / f"{name}.toml"))


def load_plant(name_or_path: str | Path) -> Plant:
    """A validated Plant from an example name ("unicycle", "vtol") or a path to a plant file."""
    text = str(name_or_path)
    if text in EXAMPLES:
        path = example_path(text)
    else:
        path = Path(text)
        if not path.exists():
            raise ValueError(
                f"plant: {text!r} is neither a known example {list(EXAMPLES)} nor an existing plant file"
            )
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"plant file {path}: not valid TOML ({exc})") from exc
    return plant_from_dict(data, source=str(path))


def _section(data: dict, key: str, source: str) -> dict:
    if key not in data or not isinstance(data[key], dict):
        raise ValueError(f"plant file {source}: missing table [{key}]")
    return data[key]


def _array(value, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field}: expected a numeric (ragged-free) array, got {value!r}") from exc
    return arr


def plant_from_dict(data: dict, source: str = "<dict>") -> Plant:
    """Build a Plant from the parsed contents of a plant file (see module docstring)."""
    fmt = data.get("format")
    if fmt != FORMAT:
        raise ValueError(f"plant file {source}: format: expected {FORMAT!r}, got {fmt!r}")
    dims = {k: v for k, v in _section(data, "dimensions", source).items()}
    par = _section(data, "parameters", source)
    for k in ("names", "lower", "upper", "rate"):
        if k not in par:
            raise ValueError(f"plant file {source}: parameters.{k} is missing")
    box = ParameterBox(tuple(par["names"]), par["lower"], par["upper"], par["rate"])
    dl = _section(data, "delay", source)
    for k in ("tau0", "grad", "tau_bar"):
        if k not in dl:
            raise ValueError(f"plant file {source}: delay.{k} is missing")
    delay = Delay(dl["tau0"], dl["grad"], dl["tau_bar"])
    pat = _section(data, "patterns", source)
    if "matrices" in pat:
        mats = _array(pat["matrices"], "patterns.matrices")
        names = tuple(pat.get("names", ()))
    elif "circulant" in pat:
        spec = pat["circulant"]
        N, sigmas = int(spec["N"]), list(spec.get("sigmas", range(1, (int(spec["N"]) - 1) // 2 + 1)))
        mats = np.stack([circulant(N, int(s)) for s in sigmas])
        names = tuple(f"sigma={s}" for s in sigmas)
    else:
        raise ValueError(f"plant file {source}: patterns: expected 'matrices' or 'circulant', got neither")
    if mats.size == 0:
        raise ValueError("patterns.matrices: expected a non-empty family, got an empty list")
    family = PatternFamily(mats, names)
    lam_range = tuple(pat.get("lambda_range", (family.lam_min, family.lam_max)))
    if len(lam_range) != 2:
        raise ValueError(f"patterns.lambda_range: expected [lo, hi], got {list(lam_range)}")

    mats_tbl = data.get("matrices", {})
    parts: dict[str, np.ndarray] = {}
    for key, terms in mats_tbl.items():
        if key not in PART_KEYS:
            raise ValueError(f"matrices.{key}: unknown matrix part; expected one of {list(PART_KEYS)}")
        if not isinstance(terms, dict):
            raise ValueError(f"matrices.{key}: expected a table with 'const' and parameter names")
        unknown = set(terms) - {"const", *box.names}
        if unknown:
            raise ValueError(
                f"matrices.{key}: unknown terms {sorted(unknown)}; expected 'const' or one of {list(box.names)}"
            )
        given = {t: _array(v, f"matrices.{key}.{t}") for t, v in terms.items()}
        shapes = {t: a.shape for t, a in given.items()}
        if len(set(shapes.values())) != 1 or next(iter(shapes.values())).__len__() != 2:
            raise ValueError(f"matrices.{key}: expected 2-D terms of one common shape, got shapes {shapes}")
        shape = next(iter(shapes.values()))
        stack = np.zeros((box.s + 1, *shape))
        if "const" in given:
            stack[0] = given["const"]
        for j, nm in enumerate(box.names):
            if nm in given:
                stack[1 + j] = given[nm]
        parts[key] = stack
    return Plant(
        name=str(data.get("name", Path(source).stem)),
        dims=dims,
        box=box,
        delay=delay,
        patterns=family,
        parts=parts,
        lam_range=lam_range,
        description=str(data.get("description", "")),
        units=dict(data.get("units", {})),
    )
