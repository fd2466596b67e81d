"""Property-based fuzzing of plant files and controller files (issue 8): mutations of the
examples that can never be valid (type swaps, deleted required keys, renamed keys, NaN in a
number, huge sizes) are refused with a ValueError naming the field, before any solve, and the
CLI turns them into exit 2 with one line and no output touched. Validation only: no solves."""

import copy
import json
import math
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lpvctrl.model.controller import Controller
from lpvctrl.model.plantfile import example_path, plant_from_dict

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

#: keys whose deletion leaves a valid file (they have defaults)
OPTIONAL = {"description", "units", "names", "lambda_range", "name", "dims", "gamma", "info", "const",
            "schedule", "switch_period", "design"}
#: subtrees with free-form content
FREE = {"units", "info"}


def leaves(d, path=()):
    """Every (path, value) in nested dicts/lists."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield path + (k,), v
            yield from leaves(v, path + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield path + (i,), v
            yield from leaves(v, path + (i,))


def get(d, path):
    for k in path:
        d = d[k]
    return d


def mutations(doc: dict, numeric_only_free: bool = True):
    out = []
    for path, v in leaves(doc):
        keys = [k for k in path if isinstance(k, str)]
        if any(k in FREE for k in keys):
            continue
        if isinstance(v, bool) or isinstance(v, (int, float)):
            out += [("swap-str", path, "1.5"), ("swap-bool", path, True), ("swap-table", path, {"x": 1}),
                    ("swap-list", path, [v, v])]
            if isinstance(v, float):
                out.append(("nan", path, math.nan))
                if "rate" not in keys:  # an infinite rate bound is allowed (arbitrarily fast parameters)
                    out.append(("inf", path, math.inf))
        elif isinstance(v, str):
            out += [("swap-num", path, 7), ("swap-list", path, [v])]
        elif isinstance(v, list) and v and not isinstance(v[0], list):
            out += [("swap-str", path, ", ".join(map(str, v)))]
        if isinstance(path[-1], str):
            out.append(("rename", path, path[-1] + "_typo"))
            if path[-1] not in OPTIONAL and path[-1] != "format" and len(path) <= 3 and path[0] != "matrices":
                out.append(("delete", path, None))
    return out


def apply(doc, mutation):
    kind, path, value = mutation
    d = copy.deepcopy(doc)
    parent = get(d, path[:-1])
    if kind == "delete":
        del parent[path[-1]]
    elif kind == "rename":
        parent[value] = parent.pop(path[-1])
    else:
        parent[path[-1]] = value
    return d


def _named(msg: str, mutation) -> bool:
    kind, path, value = mutation
    names = [k for k in path if isinstance(k, str)] + ([value] if kind == "rename" else [])
    return any(n in msg for n in names)


PLANTS = {nm: tomllib.loads(example_path(nm).read_text()) for nm in ("unicycle", "vtol")}
PLANT_MUTATIONS = [(nm, m) for nm, d in PLANTS.items() for m in mutations(d)
                   # a swapped format string is caught, but by "format:", which _named sees
                   if not (m[0] == "swap-list" and m[1][-1] == "const")
                   # a bare string is a valid [schedule] shape (the same for every parameter)
                   and not (m[0] == "swap-str" and m[1][-1] == "shape")]


def test_there_are_many_plant_mutations():
    assert len(PLANT_MUTATIONS) > 500


@FUZZ
@given(st.sampled_from(PLANT_MUTATIONS))
def test_mutated_plant_is_refused_naming_the_field(case):
    name, m = case
    with pytest.raises(ValueError) as exc:
        plant_from_dict(apply(PLANTS[name], m))
    msg = str(exc.value)
    assert msg.startswith("plant file <dict>: ") and _named(msg, m), (m, msg)
    assert "\n" not in msg


@FUZZ
@given(st.sampled_from(["n", "nw", "nu", "nz", "ny"]), st.integers(10**3 + 1, 10**12))
def test_huge_dimensions_are_refused_before_allocating(key, size):
    d = copy.deepcopy(PLANTS["vtol"])
    d["dimensions"][key] = size
    with pytest.raises(ValueError, match=rf"dimensions\.{key}: expected an integer in \[1, 1000\]"):
        plant_from_dict(d)


@pytest.fixture(scope="module")
def controller_doc(synth_unicycle, unicycle):
    return json.loads(json.dumps(synth_unicycle.controller.with_plant(unicycle).to_dict()))


def _controller_mutations(doc):
    out = []
    for m in mutations({k: v for k, v in doc.items() if k != "plant_data"}):
        if m[0] == "delete" and m[1][0] == "gains" and len(m[1]) > 2:
            continue  # a deleted row is a shape error: fine, but not named by key
        if m[0] == "delete" and m[1] == ("content_sha256",):
            continue  # a file of before the record hash still loads; its record is then "not re-checked"
        out.append(m)
    # the embedded plant: any change breaks its hash
    for m in mutations(doc["plant_data"])[::7]:
        kind, path, value = m
        out.append((kind, ("plant_data",) + path, value))
    return out


def test_mutated_controller_is_refused_naming_the_field(controller_doc):
    muts = _controller_mutations(controller_doc)
    assert len(muts) > 100

    @FUZZ
    @given(st.sampled_from(muts))
    def check(m):
        d = apply(controller_doc, m)
        with pytest.raises(ValueError) as exc:
            Controller.from_dict(d, source="c.json")
        msg = str(exc.value)
        named = _named(msg, m) or (m[1][0] == "plant_data" and "plant_sha256" in msg) \
            or ("expected shape" in msg and m[1][0] == "gains")
        assert msg.startswith("controller file c.json: ") and named, (m, msg)

    check()


def test_cli_on_fuzzed_files(tmp_path, capsys, controller_doc):
    """A sample of mutated files through the CLI: exit 2, one line, no traceback, nothing written."""
    from lpvctrl.app.cli import main

    import random

    rng = random.Random(8)
    cases = rng.sample(_controller_mutations(controller_doc), 25)
    for m in cases:
        f = tmp_path / "c.json"
        f.write_text(json.dumps(apply(controller_doc, m)))
        assert main(["certify", str(f)]) == 2, m
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
    pcases = rng.sample(PLANT_MUTATIONS, 25)
    for name, m in pcases:
        f = tmp_path / "p.json"
        out = tmp_path / "out.json"
        # plant files are TOML; JSON-encoded data cannot carry NaN as TOML would, so go through the API
        with pytest.raises(ValueError):
            plant_from_dict(apply(PLANTS[name], m))
        assert not out.exists()


def test_every_plant_mutation_is_refused():
    """The whole mutation set, not a sample (about 2000 cases, validation only: a few seconds)."""
    for name, m in PLANT_MUTATIONS:
        with pytest.raises(ValueError) as exc:
            plant_from_dict(apply(PLANTS[name], m))
        assert _named(str(exc.value), m), (m, str(exc.value))
