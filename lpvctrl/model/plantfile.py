"""Reading plant files (TOML, format ``lpvctrl-plant/1``); see ``examples/unicycle.toml``."""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from lpvctrl.model.patterns import PatternFamily, circulant
from lpvctrl.model.plant import PART_KEYS, Delay, ParameterBox, Plant
from lpvctrl.model.plantopts import parse_design, parse_schedule

__all__ = ["load_plant", "plant_from_dict", "plant_to_dict", "plant_sha256", "canonical_json", "data_sha256",
           "read_capped", "read_samples", "EXAMPLES", "example_path"]

FORMAT = "lpvctrl-plant/1"
EXAMPLES = ("unicycle", "vtol", "unicycle_physical", "vtol_physical", "diffdrive_physical")


def example_path(name: str) -> Path:
    """Path of a shipped example plant file ("unicycle" or "vtol")."""
    if name not in EXAMPLES:
        raise ValueError(f"plant: unknown example {name!r}; expected one of {list(EXAMPLES)} or a path to a .toml file")
    return Path(str(resources.files("lpvctrl") / "examples" / f"{name}.toml"))


#: the largest plant file read (bytes); $LPVCTRL_MAX_PLANT_BYTES raises it. The examples are ~3 kB.
MAX_PLANT_BYTES = 4 * 2**20
#: bounds on what a plant file may ask for before anything is allocated (each is far beyond what
#: the LMIs can handle; the synthesis and analysis builders apply their own size estimate)
MAX_DIM = 1000          # any of n, nw, nu, nz, ny
MAX_PARAMS = 12         # s: the box has 2^s vertices and 2^s rate vertices
MAX_AGENTS = 1000       # N of a pattern family (dense N x N matrices, eigendecomposed)
MAX_PATTERN_ENTRIES = 2**25  # m N^2 over the family (256 MiB of float64)
#: the largest magnitude of a finite number read from a file: 1e308 in a plant overflowed inside
#: the LMI builders (numpy warnings, then a solver that ended without a result)
MAX_MAGNITUDE = 1e12
#: the longest name (plant, parameter, pattern) read from a file
MAX_NAME_CHARS = 200
#: parameter names that would collide with a matrix term's key ('const' is the constant part)
RESERVED_NAMES = ("const",)

_TOP_KEYS = ("format", "name", "description", "units", "dimensions", "parameters", "delay", "patterns", "matrices",
             "schedule", "design")
_DIM_KEYS = ("n", "nw", "nu", "nz", "ny")
_PAR_KEYS = ("names", "lower", "upper", "rate")
_DELAY_KEYS = ("tau0", "grad", "tau_bar")
_PAT_KEYS = ("lambda_range", "names", "matrices", "circulant")
_CIRC_KEYS = ("N", "sigmas")


def max_plant_bytes() -> int:
    """The plant-file size cap: $LPVCTRL_MAX_PLANT_BYTES (validated) or :data:`MAX_PLANT_BYTES`."""
    raw = os.environ.get("LPVCTRL_MAX_PLANT_BYTES")
    if raw is None:
        return MAX_PLANT_BYTES
    if not raw.isdigit() or int(raw) <= 0:
        raise ValueError(f"$LPVCTRL_MAX_PLANT_BYTES: expected a positive integer (bytes), got {raw!r}")
    return int(raw)


def read_capped(path: Path, what: str, cap: int) -> bytes:
    """The bytes of ``path``, refusing more than ``cap`` (reads at most cap + 1 bytes, so a device
    like /dev/zero or a named pipe that never ends cannot hang the reader)."""
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a directory, expected a file")
    try:
        with open(path, "rb") as f:
            data = f.read(cap + 1)
    except OSError as exc:
        raise ValueError(f"{what} {path}: cannot be read ({exc.strerror or exc})") from exc
    if len(data) > cap:
        raise ValueError(f"{what} {path}: larger than the limit of {cap} bytes; "
                         f"expected a small text file (raise the limit with $LPVCTRL_MAX_PLANT_BYTES)")
    return data


def read_samples(path: Path) -> bytes:
    """The bytes of a ``[schedule]`` samples file, capped as plant files are."""
    return read_capped(Path(path), "schedule samples file", max_plant_bytes())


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
    raw = read_capped(path, "plant file", max_plant_bytes())
    try:
        data = tomllib.loads(raw.decode("utf-8-sig"))  # a leading byte-order mark is accepted
    except UnicodeDecodeError as exc:
        raise ValueError(f"plant file {path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except ValueError as exc:  # TOMLDecodeError, and Python's int-digits limit (a 5000-digit integer)
        raise ValueError(f"plant file {path}: not valid TOML ({str(exc)[:200]})") from None
    return plant_from_dict(data, source=str(path))


# -- strict reading: every field's type is checked, unknown keys are refused -------------------

def _kind(value) -> str:
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value[:40]!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    return type(value).__name__


def _known_keys(table: dict, known, field: str) -> None:
    for key in table:
        if key not in known:
            near = difflib.get_close_matches(str(key), [str(k) for k in known], n=1, cutoff=0.6)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            where = f"{field}.{key}" if field else str(key)
            raise ValueError(f"{where}: unknown key{hint} (expected one of {list(known)})")


def _table(data: dict, key: str, field: str | None = None, required: bool = True) -> dict:
    field = field or key
    if key not in data:
        if required:
            raise ValueError(f"[{field}]: missing table")
        return {}
    if not isinstance(data[key], dict):
        raise ValueError(f"{field}: expected a table [{field}], got {_kind(data[key])}")
    return data[key]


def _number(value, field: str) -> float:
    """A number (inf and nan pass through, for the callers that allow or refuse them); a finite
    one beyond :data:`MAX_MAGNITUDE` is refused, so nothing downstream overflows."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{field}: expected a number, got {_kind(value)}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range
        d = int(math.log10(abs(value)))
        raise ValueError(f"{field}: expected a number of magnitude at most {MAX_MAGNITUDE:g}, got an integer "
                         f"of {d + (10 ** d <= abs(value))} digits") from None
    if math.isfinite(v) and abs(v) > MAX_MAGNITUDE:
        raise ValueError(f"{field}: expected a number of magnitude at most {MAX_MAGNITUDE:g}, got {v:g}")
    return v


def _integer(value, field: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{field}: expected an integer, got {_kind(value)}")
    if not lo <= value <= hi:
        raise ValueError(f"{field}: expected an integer in [{lo}, {hi}], got {value}")
    return value


def _string(value, field: str) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{field}: expected a string, got {_kind(value)}")
    return value


def _label(value, field: str) -> str:
    """A name: a string of 1 to :data:`MAX_NAME_CHARS` printable characters (no newline, NUL or
    other control character, which would reach logs, file names and figure titles raw)."""
    text = _string(value, field)
    if not text.strip():
        raise ValueError(f"{field}: expected a non-empty name, got {text!r}")
    if len(text) > MAX_NAME_CHARS:
        raise ValueError(f"{field}: expected a name of at most {MAX_NAME_CHARS} characters, got {len(text)}")
    bad = next((c for c in text if not c.isprintable()), None)
    if bad is not None:
        raise ValueError(f"{field}: expected printable characters, got the control character {bad!r} in {text[:60]!r}")
    return text


def _strings(value, field: str) -> list[str]:
    if not isinstance(value, list):
        raise ValueError(f"{field}: expected a list of strings, got {_kind(value)}")
    return [_string(v, f"{field}[{i}]") for i, v in enumerate(value)]


def _numbers(value, field: str, length: int | None = None) -> list[float]:
    if not isinstance(value, list):
        raise ValueError(f"{field}: expected a list of numbers, got {_kind(value)}")
    if length is not None and len(value) != length:
        raise ValueError(f"{field}: expected {length} numbers (one per parameter), got {len(value)}")
    return [_number(v, f"{field}[{i}]") for i, v in enumerate(value)]


def _nested(value, field: str, depth: int) -> np.ndarray:
    """A rectangular ``depth``-deep list of numbers (a matrix for depth 2) as a float array."""
    def walk(v, where: str, d: int):
        if d == 0:
            return _number(v, where)
        if not isinstance(v, list):
            raise ValueError(f"{where}: expected a list ({'rows' if d == depth else 'entries'}), got {_kind(v)}")
        if not v:
            what = "family" if (d == depth == 3) else "list"
            raise ValueError(f"{where}: expected a non-empty {what}, got an empty list")
        out = [walk(x, f"{where}[{i}]", d - 1) for i, x in enumerate(v)]
        if d > 1 and len({len(x) for x in out}) != 1:
            raise ValueError(f"{where}: expected rows of equal length, got lengths {[len(x) for x in out]}")
        return out

    return np.asarray(walk(value, field, depth), dtype=float)


def plant_from_dict(data: dict, source: str = "<dict>") -> Plant:
    """Build a Plant from the parsed contents of a plant file (see module docstring).

    Every error is a ValueError that starts with "plant file SOURCE:" and names the field.
    """
    try:
        return _plant_from_dict(data, source)
    except ValueError as exc:
        msg = str(exc)
        prefix = f"plant file {source}: "
        raise type(exc)(msg if msg.startswith(prefix) else prefix + msg) from None


def _plant_from_dict(data, source: str) -> Plant:
    if not isinstance(data, dict):
        raise ValueError(f"expected a table of plant data, got {_kind(data)}")
    fmt = data.get("format")
    if fmt != FORMAT:
        raise ValueError(f"format: expected {FORMAT!r}, got {fmt!r}")
    _known_keys(data, _TOP_KEYS, "")
    name = _label(data["name"] if "name" in data else Path(source).stem, "name")
    description = _string(data.get("description", ""), "description")
    units_tbl = _table(data, "units", required=False)
    units = {str(k): _string(v, f"units.{k}") for k, v in units_tbl.items()}

    dims_tbl = _table(data, "dimensions")
    _known_keys(dims_tbl, _DIM_KEYS, "dimensions")
    dims = {}
    for k in _DIM_KEYS:
        if k not in dims_tbl:
            raise ValueError(f"dimensions.{k}: missing (expected a positive integer)")
        dims[k] = _integer(dims_tbl[k], f"dimensions.{k}", 1, MAX_DIM)

    par = _table(data, "parameters")
    _known_keys(par, _PAR_KEYS, "parameters")
    for k in _PAR_KEYS:
        if k not in par:
            raise ValueError(f"parameters.{k}: missing")
    names = [_label(v, f"parameters.names[{i}]") for i, v in enumerate(_strings(par["names"], "parameters.names"))]
    for i, nm in enumerate(names):
        if nm in RESERVED_NAMES:  # matrices.KEY.const is the constant part: a parameter 'const' doubled it
            raise ValueError(f"parameters.names[{i}]: {nm!r} is reserved (the constant term of [matrices]); "
                             f"expected another name")
    if not 1 <= len(names) <= MAX_PARAMS:
        raise ValueError(f"parameters.names: expected 1 to {MAX_PARAMS} scheduling parameters, got {len(names)}")
    s = len(names)
    box = ParameterBox(tuple(names), *(_numbers(par[k], f"parameters.{k}", s) for k in ("lower", "upper", "rate")))

    dl = _table(data, "delay")
    _known_keys(dl, _DELAY_KEYS, "delay")
    for k in _DELAY_KEYS:
        if k not in dl:
            raise ValueError(f"delay.{k}: missing")
    delay = Delay(_number(dl["tau0"], "delay.tau0"), _numbers(dl["grad"], "delay.grad", s),
                  _number(dl["tau_bar"], "delay.tau_bar"))

    pat = _table(data, "patterns")
    _known_keys(pat, _PAT_KEYS, "patterns")
    if "matrices" in pat and "circulant" in pat:
        raise ValueError("patterns: expected 'matrices' or 'circulant', got both")
    if "matrices" in pat:
        mats = _nested(pat["matrices"], "patterns.matrices", 3)
        m, N = mats.shape[0], mats.shape[1]
        if mats.shape[1] != mats.shape[2]:
            raise ValueError(f"patterns.matrices: expected square N x N matrices, got shape {mats.shape[1:]}")
        pnames = tuple(_label(v, f"patterns.names[{i}]") for i, v in enumerate(_strings(pat["names"], "patterns.names"))) \
            if "names" in pat else ()
        if pnames and len(pnames) != m:
            raise ValueError(f"patterns.names: expected {m} names (one per matrix), got {len(pnames)}")
    elif "circulant" in pat:
        spec = _table(pat, "circulant", "patterns.circulant")
        _known_keys(spec, _CIRC_KEYS, "patterns.circulant")
        if "N" not in spec:
            raise ValueError("patterns.circulant.N: missing (expected the number of agents, an integer >= 3)")
        N = _integer(spec["N"], "patterns.circulant.N", 3, MAX_AGENTS)
        if "sigmas" in spec:
            if not isinstance(spec["sigmas"], list) or not spec["sigmas"]:
                raise ValueError(f"patterns.circulant.sigmas: expected a non-empty list of integers, "
                                 f"got {_kind(spec['sigmas'])}")
            sigmas = [_integer(v, f"patterns.circulant.sigmas[{i}]", 1, (N - 1) // 2)
                      for i, v in enumerate(spec["sigmas"])]
        else:
            sigmas = list(range(1, (N - 1) // 2 + 1))
        if "names" in pat:
            raise ValueError("patterns.names: not allowed with 'circulant' (the names are sigma=1, sigma=2, ...)")
        m = len(sigmas)
        pnames = tuple(f"sigma={q}" for q in sigmas)
    else:
        raise ValueError("patterns: expected 'matrices' or 'circulant', got neither")
    if N > MAX_AGENTS:
        raise ValueError(f"patterns: expected N <= {MAX_AGENTS} agents, got N = {N}")
    if m * N * N > MAX_PATTERN_ENTRIES:
        raise ValueError(f"patterns: {m} topologies of {N} x {N} are {m * N * N} entries, more than the limit "
                         f"{MAX_PATTERN_ENTRIES}; expected a smaller family")
    if "circulant" in pat:
        mats = np.stack([circulant(N, int(q)) for q in sigmas])
    family = PatternFamily(mats, pnames)
    if "lambda_range" in pat:
        lam_range = tuple(_numbers(pat["lambda_range"], "patterns.lambda_range"))
        if len(lam_range) != 2:
            raise ValueError(f"patterns.lambda_range: expected [lo, hi], got {list(lam_range)}")
    else:
        lam_range = (family.lam_min, family.lam_max)

    mats_tbl = _table(data, "matrices", required=False)
    _known_keys(mats_tbl, PART_KEYS, "matrices")
    parts: dict[str, np.ndarray] = {}
    for key, terms in mats_tbl.items():
        if not isinstance(terms, dict):
            raise ValueError(f"matrices.{key}: expected a table with 'const' and parameter names, got {_kind(terms)}")
        _known_keys(terms, ("const", *box.names), f"matrices.{key}")
        given = {t: _nested(v, f"matrices.{key}.{t}", 2) for t, v in terms.items()}
        shapes = {t: a.shape for t, a in given.items()}
        if len(set(shapes.values())) > 1:
            raise ValueError(f"matrices.{key}: expected terms of one common shape, got shapes {shapes}")
        if not given:
            continue
        shape = next(iter(shapes.values()))
        stack = np.zeros((box.s + 1, *shape))
        if "const" in given:
            stack[0] = given["const"]
        for j, nm in enumerate(box.names):
            if nm in given:
                stack[1 + j] = given[nm]
        parts[key] = stack
    base = None if source.startswith("<") else Path(source).parent
    schedule = parse_schedule(data["schedule"], box, base, read_samples) if "schedule" in data else None
    design = parse_design(data["design"], box, dims["n"]) if "design" in data else None
    return Plant(name=name, dims=dims, box=box, delay=delay, patterns=family, parts=parts,
                 lam_range=lam_range, description=description, units=units, schedule=schedule, design=design)


# -- the canonical plant data a controller file embeds ------------------------------------------

def plant_to_dict(plant: Plant) -> dict:
    """The plant as plant-file data (format ``lpvctrl-plant/1``, explicit pattern matrices, every
    non-zero part with its const and parameter terms): ``plant_from_dict(plant_to_dict(p))``
    rebuilds the same plant, whatever file (comments, circulant shorthand, spacing) it came from.
    The ``[schedule]`` and ``[design]`` tables are not dynamics and are left out (so the sha256
    of a plant does not change with the signal it is run on or the options it is designed with)."""
    mats: dict[str, dict] = {}
    for key in PART_KEYS:
        stack = plant.parts[key]
        if not np.any(stack):
            continue
        terms = {"const": stack[0].tolist()}
        for j, nm in enumerate(plant.params):
            if np.any(stack[1 + j]):
                terms[nm] = stack[1 + j].tolist()
        mats[key] = terms
    return {
        "format": FORMAT,
        "name": plant.name,
        "description": plant.description,
        "units": dict(plant.units),
        "dimensions": {k: int(plant.dims[k]) for k in _DIM_KEYS},
        "parameters": {"names": list(plant.params), "lower": plant.box.lower.tolist(),
                       "upper": plant.box.upper.tolist(), "rate": plant.box.rate.tolist()},
        "delay": {"tau0": plant.delay.tau0, "grad": plant.delay.grad.tolist(), "tau_bar": plant.delay.tau_bar},
        "patterns": {"lambda_range": list(plant.lam_range), "names": list(plant.patterns.names),
                     "matrices": np.asarray(plant.patterns.matrices).tolist()},
        "matrices": mats,
    }


def canonical_json(data) -> str:
    """The one JSON spelling that hashes are taken over (sorted keys, no spaces, no NaN)."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def data_sha256(data) -> str:
    return hashlib.sha256(canonical_json(data).encode()).hexdigest()


def plant_sha256(plant: Plant) -> str:
    """sha256 of the plant's canonical data (:func:`plant_to_dict`): equal for equal plants."""
    return data_sha256(plant_to_dict(plant))
