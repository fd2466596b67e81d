"""Campaign specs (TOML, format ``lpvctrl-campaign/1``): what to run, over which sweep axes.

A spec names the plant, the controller, the engine and the sweep::

    format = "lpvctrl-campaign/1"
    name = "vtol-smoke"
    engine = "netsim"                 # built in; or "python:MODULE:FUNCTION" (e.g. sim.campaign:physics_task)
    plant = "vtol"                    # example name or plant file (relative to the spec's folder)
    controller = "published"          # or a controller JSON file
    gamma_certified = "certify"       # "certify" (run lpvctrl's certificate once), "controller"
                                      # (the one recorded in the controller file), or "none"

    [grid]                            # lists: Cartesian product, one dataset dimension each
    switch_period = [0.5, 2.0]
    disturbance = ["pulse", "step"]

    [random]                          # seeded draws: one dimension "draw" of size `draws`
    draws = 5
    seed = 7
    amplitude = {uniform = [0.1, 1.0]}      # also loguniform = [lo, hi], integers = [lo, hi] (inclusive),
    channels = {choice = ["all", "0"]}      # choice = [values ...]

    [fixed]                           # the same value in every scenario
    duration = 20.0

Every axis name must be one the engine knows (:attr:`Engine.axes`); unknown keys anywhere are
rejected with the nearest valid name. A scenario is the dict of all axis values (engine defaults
for the axes the spec leaves out); its ``seed`` is the grid/fixed value when the spec gives one,
else drawn from ``[random] seed`` per draw index (so the grid cells of one draw share their
random numbers: paired comparisons across the grid).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lpvctrl.campaign.axes import Axis, suggest

__all__ = ["FORMAT", "CampaignSpec", "load_spec", "spec_from_dict", "Axis", "suggest"]

FORMAT = "lpvctrl-campaign/1"
TOP_KEYS = ("format", "name", "description", "engine", "plant", "controller", "gamma_certified",
            "grid", "random", "fixed")
GAMMA_SOURCES = ("certify", "controller", "none")
DRAW_KINDS = ("uniform", "loguniform", "integers", "choice")


def _unknown(where: str, keys, valid) -> None:
    for k in keys:
        if k not in valid:
            raise ValueError(f"{where}: unknown key {k!r}{suggest(k, valid)}; expected one of {sorted(valid)}")


@dataclass
class CampaignSpec:
    """A validated campaign spec. ``grid``: {axis: list}; ``random``: {axis: (kind, args)};
    ``fixed``: {axis: value}; ``draws``/``random_seed``: the random block."""

    name: str
    description: str
    engine: str
    plant: str
    controller: str
    gamma_source: str
    grid: dict[str, list]
    random: dict[str, tuple[str, list]]
    fixed: dict[str, Any]
    draws: int
    random_seed: int
    axes: dict[str, Axis]
    source: str = "<dict>"
    raw: dict = field(default_factory=dict)

    # -- the sweep -------------------------------------------------------------------
    @property
    def dims(self) -> tuple[str, ...]:
        """Dataset dimensions: the grid axes in spec order, then "draw"."""
        return tuple(self.grid) + ("draw",)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.grid.values()) + (self.draws,)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def random_values(self) -> dict[str, np.ndarray]:
        """The seeded draws: {axis: (draws,)} (plus "seed" when the spec gives no seed axis)."""
        rng = np.random.default_rng(self.random_seed)
        out = {}
        for name, (kind, args) in self.random.items():
            if kind == "uniform":
                v = rng.uniform(args[0], args[1], self.draws)
            elif kind == "loguniform":
                v = np.exp(rng.uniform(math.log(args[0]), math.log(args[1]), self.draws))
            elif kind == "integers":
                v = rng.integers(args[0], args[1] + 1, self.draws)
            else:
                v = np.array(args, dtype=object)[rng.integers(0, len(args), self.draws)]
            out[name] = v
        if "seed" not in self.grid and "seed" not in self.fixed and "seed" not in self.random:
            out["seed"] = rng.integers(0, 2**31 - 1, self.draws)
        return out

    def scenario(self, index: int, _rv: dict | None = None) -> dict[str, Any]:
        """The scenario at flat (C-order) index over :attr:`shape`: every axis with its value."""
        if not 0 <= index < self.size:
            raise ValueError(f"scenario: expected an index in [0, {self.size - 1}], given {index}")
        pos = np.unravel_index(index, self.shape)
        rv = self.random_values() if _rv is None else _rv
        sc = {k: a.default for k, a in self.axes.items()}
        sc.update(self.fixed)
        for (k, vals), p in zip(self.grid.items(), pos[:-1]):
            sc[k] = vals[int(p)]
        d = int(pos[-1])
        for k, v in rv.items():
            sc[k] = self.axes[k].coerce(f"random.{k}", v[d].item() if hasattr(v[d], "item") else v[d])
        return sc

    def scenarios(self) -> list[dict[str, Any]]:
        rv = self.random_values()
        return [self.scenario(i, rv) for i in range(self.size)]

    def text(self) -> str:
        """The canonical JSON of the parsed spec (stored in the results' attrs)."""
        return json.dumps(self.raw, default=str)  # key order kept: it fixes the grid order

    def digest(self) -> str:
        return hashlib.sha256(self.text().encode()).hexdigest()

    def resolve(self, ref: str) -> str:
        """A plant/controller reference: names stay, paths are taken relative to the spec's folder."""
        from lpvctrl.model.plantfile import EXAMPLES

        if ref == "published" or ref in EXAMPLES or self.source.startswith("<"):
            return ref
        p = Path(ref)
        return str(p if p.is_absolute() else (Path(self.source).parent / p))


def load_spec(path: str | Path) -> CampaignSpec:
    """A validated spec from a TOML file; ValueError naming the field otherwise."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"spec: {str(path)!r} is not a file")
    from lpvctrl.model.plantfile import read_capped

    raw = read_capped(path, "spec", 4 * 2**20)
    try:
        data = tomllib.loads(raw.decode("utf-8-sig"))  # a leading byte-order mark is accepted
    except UnicodeDecodeError as exc:
        raise ValueError(f"spec {path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except ValueError as exc:  # TOMLDecodeError, and Python's int-digits limit
        raise ValueError(f"spec {path}: not valid TOML ({str(exc)[:200]})") from None
    return spec_from_dict(data, source=str(path))


def spec_from_dict(data: dict, source: str = "<dict>") -> CampaignSpec:
    from lpvctrl.campaign.tasks import resolve_engine

    where = f"spec {source}"
    _unknown(where, data, TOP_KEYS)
    if data.get("format") != FORMAT:
        raise ValueError(f"{where}: format: expected {FORMAT!r}, given {data.get('format')!r}")
    for k in ("name", "plant"):
        if not isinstance(data.get(k), str) or not data[k]:
            raise ValueError(f"{where}: {k}: expected a non-empty string, given {str(data.get(k))[:60]!r}")
    from lpvctrl.model.plantfile import _label

    try:
        _label(data["name"], "name")  # printable and short: it names the progress bar and the report
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    engine_name = data.get("engine", "netsim")
    if not isinstance(engine_name, str):
        raise ValueError(f"{where}: engine: expected 'netsim' or 'python:MODULE:FUNCTION', given {engine_name!r}")
    engine = resolve_engine(engine_name)
    ctrl = data.get("controller", "published")
    if not isinstance(ctrl, str):
        raise ValueError(f"{where}: controller: expected 'published' or a controller file name, given {ctrl!r}")
    gsrc = data.get("gamma_certified", "certify")
    if gsrc not in GAMMA_SOURCES:
        raise ValueError(f"{where}: gamma_certified: expected one of {list(GAMMA_SOURCES)}, given {gsrc!r}"
                         f"{suggest(str(gsrc), GAMMA_SOURCES)}")
    axes = engine.axes
    seen: dict[str, str] = {}

    def axis(tab: str, k: str) -> Axis:
        if k not in axes:
            raise ValueError(f"{where}: {tab}.{k}: unknown axis for engine {engine_name!r}{suggest(k, axes)}; "
                             f"expected one of {sorted(axes)}")
        if k in seen:
            raise ValueError(f"{where}: {tab}.{k}: axis already given in [{seen[k]}]")
        seen[k] = tab
        return axes[k]

    grid = {}
    g = data.get("grid", {})
    if not isinstance(g, dict):
        raise ValueError(f"{where}: grid: expected a table of axis = [values]")
    for k, v in g.items():
        a = axis("grid", k)
        if not isinstance(v, list) or not v:
            raise ValueError(f"{where}: grid.{k}: expected a non-empty list of values, given {v!r}")
        vals = [a.coerce(f"{where}: grid.{k}[{i}]", x) for i, x in enumerate(v)]
        if len(set(map(repr, vals))) != len(vals):
            raise ValueError(f"{where}: grid.{k}: values repeat ({vals})")
        grid[k] = vals
    fixed = {}
    f = data.get("fixed", {})
    if not isinstance(f, dict):
        raise ValueError(f"{where}: fixed: expected a table of axis = value")
    for k, v in f.items():
        fixed[k] = axis("fixed", k).coerce(f"{where}: fixed.{k}", v)
    r = dict(data.get("random", {}))
    if not isinstance(data.get("random", {}), dict):
        raise ValueError(f"{where}: random: expected a table")
    draws = r.pop("draws", 1)
    rseed = r.pop("seed", 0)
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise ValueError(f"{where}: random.draws: expected a positive integer, given {draws!r}")
    if isinstance(rseed, bool) or not isinstance(rseed, int) or rseed < 0:
        raise ValueError(f"{where}: random.seed: expected a non-negative integer, given {rseed!r}")
    rand = {}
    for k, v in r.items():
        a = axis("random", k)
        if not isinstance(v, dict) or len(v) != 1:
            raise ValueError(f"{where}: random.{k}: expected one draw such as {{uniform = [lo, hi]}} or "
                             f"{{choice = [...]}}, given {v!r}")
        (kind, args), = v.items()
        if kind not in DRAW_KINDS:
            raise ValueError(f"{where}: random.{k}: unknown draw {kind!r}{suggest(kind, DRAW_KINDS)}; "
                             f"expected one of {list(DRAW_KINDS)}")
        if not isinstance(args, list) or not args:
            raise ValueError(f"{where}: random.{k}.{kind}: expected a list, given {args!r}")
        if kind == "choice":
            args = [a.coerce(f"{where}: random.{k}.choice[{i}]", x) for i, x in enumerate(args)]
        else:
            base = a.type.rstrip("?")
            if len(args) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in args) \
                    or not args[0] < args[1] + (1 if kind == "integers" else 0):
                raise ValueError(f"{where}: random.{k}.{kind}: expected [low, high] with low < high, given {args!r}")
            if kind == "integers" and base != "int":
                raise ValueError(f"{where}: random.{k}: integers draws need an integer axis ({k} is {a.type})")
            if kind != "integers" and base != "float":
                raise ValueError(f"{where}: random.{k}: {kind} draws need a float axis ({k} is {a.type})")
            if kind == "loguniform" and args[0] <= 0:
                raise ValueError(f"{where}: random.{k}.loguniform: expected 0 < low, given {args!r}")
        rand[k] = (kind, list(args))
    spec = CampaignSpec(
        name=data["name"], description=str(data.get("description", "")), engine=engine_name,
        plant=data["plant"], controller=ctrl, gamma_source=gsrc, grid=grid, random=rand, fixed=fixed,
        draws=draws, random_seed=rseed, axes=dict(axes), source=source, raw=data)
    if spec.size > 10**7:
        raise ValueError(f"{where}: the sweep has {spec.size} scenarios; expected at most 10^7")
    engine.check(spec)
    return spec


def product_size(grid: dict[str, list]) -> int:
    return int(np.prod([len(v) for v in grid.values()])) if grid else 1

