"""Issue 8, the rest: every kind of bad input is refused before work with exit 2, one line that
names the field, no traceback, and no output touched (table of kinds: /work/notes/readme_harden.md)."""

import copy
import os
import time
import tomllib

import numpy as np
import pytest

from lpvctrl.app.cli import main
from lpvctrl.model.plantfile import example_path, load_plant, plant_from_dict


def to_toml(d: dict) -> str:
    """A minimal TOML writer for plant data (scalars, lists, one or two levels of tables)."""
    import json

    def val(v):
        return json.dumps(v) if not isinstance(v, bool) else str(v).lower()

    head = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    body = []
    for k, v in d.items():
        if isinstance(v, dict):
            body.append(f"[{k}]")
            body += [f"{kk} = {val(vv)}" for kk, vv in v.items() if not isinstance(vv, dict)]
            for kk, vv in v.items():
                if isinstance(vv, dict):
                    body.append(f"[{k}.{kk}]")
                    body += [f"{a} = {val(b)}" for a, b in vv.items()]
    return "\n".join(head + body) + "\n"


def raw(name="unicycle"):
    return tomllib.loads(example_path(name).read_text())


def _set(path, value):
    def m(d):
        *head, last = path
        for k in head:
            d = d[k]
        d[last] = value
    return m


def _del(path):
    def m(d):
        *head, last = path
        for k in head:
            d = d[k]
        del d[last]
    return m


def _rename(path, new):
    def m(d):
        *head, last = path
        for k in head:
            d = d[k]
        d[new] = d.pop(last)
    return m


PLANT_CASES = [
    ("string for a number", _set(["parameters", "rate"], ["5", 5.0]), r"parameters\.rate\[0\]: expected a number, got the string '5'"),
    ("string scalar", _set(["delay", "tau_bar"], "0.09"), r"delay\.tau_bar: expected a number, got the string"),
    ("boolean for an integer", _set(["dimensions", "n"], True), r"dimensions\.n: expected an integer, got the boolean true"),
    ("float for an integer", _set(["dimensions", "nu"], 2.0), r"dimensions\.nu: expected an integer"),
    ("list for a scalar", _set(["delay", "tau0"], [0.0]), r"delay\.tau0: expected a number, got a list"),
    ("names as one string", _set(["parameters", "names"], "rho1, rho2"), r"parameters\.names: expected a list of strings, got the string"),
    ("misspelt lambda_range", _rename(["patterns", "lambda_range"], "lamda_range"), r"patterns\.lamda_range: unknown key; did you mean 'lambda_range'\?"),
    ("unknown top key", _set(["colour"], "red"), r"colour: unknown key"),
    ("misspelt matrix part", _rename(["matrices", "B_a1"], "Ba1"), r"matrices\.Ba1: unknown key; did you mean 'B_a1'\?"),
    ("misspelt term", _rename(["matrices", "A_a1", "rho1"], "rho_1"), r"matrices\.A_a1\.rho_1: unknown key; did you mean 'rho1'\?"),
    ("circulant without N", lambda d: d.__setitem__("patterns", {"circulant": {"sigmas": [1]}}), r"patterns\.circulant\.N: missing"),
    ("circulant N a string", lambda d: d.__setitem__("patterns", {"circulant": {"N": "5"}}), r"patterns\.circulant\.N: expected an integer, got the string"),
    ("ragged matrix", _set(["matrices", "A_a1", "const"], [[0.0, 0.0], [0.0]]), r"matrices\.A_a1\.const: expected rows of equal length"),
    ("string in a matrix", _set(["matrices", "A_a1", "const"], [[0.0, "x"], [0.0, 0.0]]), r"matrices\.A_a1\.const\[0\]\[1\]: expected a number"),
    ("NaN in a matrix", _set(["matrices", "A_a1", "const"], [[0.0, float("nan")], [0.0, 0.0]]), r"matrices\.A_a1: expected finite entries"),
    ("NaN bound", _set(["parameters", "upper"], [float("nan"), 1.0]), r"parameters\.upper: expected finite values"),
    ("wrong count", _set(["parameters", "lower"], [0.0]), r"parameters\.lower: expected 2 numbers"),
    ("missing table", _del(["delay"]), r"\[delay\]: missing table"),
    ("table is a string", _set(["dimensions"], "n=2"), r"dimensions: expected a table"),
    ("huge dimension", _set(["dimensions", "n"], 10**9), r"dimensions\.n: expected an integer in \[1, 1000\]"),
    ("too many parameters", lambda d: d["parameters"].__setitem__("names", [f"r{i}" for i in range(40)]), r"parameters\.names: expected 1 to 12"),
    ("huge circulant", lambda d: d.__setitem__("patterns", {"circulant": {"N": 10**7}}), r"patterns\.circulant\.N: expected an integer in \[3, 1000\]"),
    ("names with circulant", lambda d: d.__setitem__("patterns", {"circulant": {"N": 5}, "names": ["a", "b"]}), r"patterns\.names: not allowed"),
    ("description a number", _set(["description"], 3), r"description: expected a string"),
]


@pytest.mark.parametrize("what,mutate,pattern", PLANT_CASES, ids=[c[0] for c in PLANT_CASES])
def test_plant_file_kinds(what, mutate, pattern):
    d = copy.deepcopy(raw())
    mutate(d)
    with pytest.raises(ValueError, match=r"^plant file <dict>: " + pattern):
        plant_from_dict(d)


def test_bad_plant_through_the_cli(tmp_path, capsys):
    d = raw()
    d["patterns"]["lamda_range"] = d["patterns"].pop("lambda_range")
    f = tmp_path / "p.toml"
    f.write_text(to_toml(d))
    out = tmp_path / "c.json"
    assert main(["synth", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'lambda_range'" in err and not out.exists()


def test_dev_zero_and_big_files_end_at_once(tmp_path, capsys):
    t = time.perf_counter()
    with pytest.raises(ValueError, match=r"plant file /dev/zero: larger than the limit"):
        load_plant("/dev/zero")
    assert time.perf_counter() - t < 5
    big = tmp_path / "big.toml"
    big.write_text(example_path("unicycle").read_text() + "#" * (5 * 2**20))
    assert main(["certify", "--published", "unicycle", "--plant", str(big)]) == 2
    assert "larger than the limit" in capsys.readouterr().err
    with pytest.raises(ValueError, match="is a directory"):
        load_plant(tmp_path)


def _big_plant(n: int):
    d = raw("vtol")
    d["dimensions"]["n"] = n
    d["matrices"] = {"A_a1": {"const": (-np.eye(n)).tolist()}, "B_a1": {"const": np.ones((n, 5)).tolist()},
                     "B_a2": {"const": np.ones((n, 2)).tolist()}, "C_a21": {"const": np.ones((1, n)).tolist()},
                     "C_a11": {"const": np.ones((6, n)).tolist()}}
    return d


def test_size_guard_refuses_with_the_estimate(tmp_path, capsys, monkeypatch):
    f = tmp_path / "big.toml"
    f.write_text(to_toml(_big_plant(200)))
    t = time.perf_counter()
    assert main(["synth", str(f), "--out", str(tmp_path / "c.json"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert time.perf_counter() - t < 30
    # the basis alone is (size + 1) x size float64 with size = 2*20100 + 4*80200 + 2*(80000 + 200) + 801 + 1
    size = 2 * 20100 + 4 * 80200 + 2 * 80200 + 2 * 200 * 2 + 2 + 1
    assert f"in {size} decision variables" in err and "LPVCTRL_MAX_MEMORY_GB" in err
    assert float(err.split("need about ")[1].split(" GB")[0]) > 8 * (size + 1) * size / 1e9 * 0.999
    # the limit is the user's to raise, and a small one refuses the examples too
    monkeypatch.setenv("LPVCTRL_MAX_MEMORY_GB", "0.001")
    assert main(["synth", "vtol", "--out", str(tmp_path / "v.json"), "--quiet"]) == 2
    assert "above the limit of 0.001 GB" in capsys.readouterr().err
    monkeypatch.setenv("LPVCTRL_MAX_MEMORY_GB", "lots")
    assert main(["synth", "vtol", "--out", str(tmp_path / "v.json"), "--quiet"]) == 2
    assert "LPVCTRL_MAX_MEMORY_GB: expected a positive number" in capsys.readouterr().err


@pytest.mark.parametrize("args,pattern", [
    (["synth", "unicycle", "--out", "{d}"], r"--out: expected a \.json file name"),
    (["synth", "unicycle", "--out", "{d}/c.txt"], r"--out: expected a \.json file name"),
    (["synth", "unicycle", "--out", "{f}/c.json"], r"--out: cannot create .* is a file, not a directory"),
    (["synth", "unicycle", "--out", "/proc/c.json"], r"--out: cannot write"),
    (["synth", "unicycle", "--out", "{d}/c.json", "--grid", "5"], r"--grid: only used with --mode grid"),
    (["synth", "unicycle", "--out", "{d}/c.json", "--certify-solver", "NOPE"], r"--certify-solver: .*got 'NOPE'"),
    (["examples", "--out", "{f}"], r"--out: expected a directory"),
    (["simulate", "unicycle", "--out", "{d}/r.npz", "--rerun", "{d}/r.txt"], r"--rerun: expected a \.rrd file name"),
    (["simulate", "unicycle", "--out", "{d}/r.npz", "--agents", "2"], r"--agents: expected an integer in \[3"),
    (["simulate", "unicycle", "--out", "{d}/r.npz", "--duration", "1e12"], r"--duration/--agents: .* GB, above the limit"),
    (["simulate", "unicycle", "--out", "{d}/r.npz", "--agents", "200000", "--duration", "100"], r"above the limit"),
    (["figures", "--out", "{f}"], r"--out: expected a directory"),
    (["delay-margin", "--A", "[[1, 2]]", "--Ad", "[[0]]"], r"--A: expected a square matrix"),
    (["delay-margin", "--A", "[[1]]", "--Ad", "nope"], r"--Ad: expected a JSON matrix"),
    (["certify", "--published", "vtol", "--solver", "NOPE"], r"--solver: "),
])
def test_cli_refuses_before_work(tmp_path, capsys, args, pattern):
    import re

    f = tmp_path / "file"
    f.write_text("keep")
    args = [a.format(d=tmp_path, f=f) for a in args]
    before = sorted(os.listdir(tmp_path))
    t = time.perf_counter()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert time.perf_counter() - t < 20
    assert err.count("\n") == 1 and re.search(pattern, err), err
    assert sorted(os.listdir(tmp_path)) == before and f.read_text() == "keep"


def test_delay_margin_unstable_without_delay(capsys):
    assert main(["delay-margin", "--A", "[[1]]", "--Ad", "[[0.5]]", "--hi", "1"]) == 1
    out = capsys.readouterr().out
    assert "no delay is certified" in out and "unstable without delay" in out and "tau =" not in out


def test_negative_gamma_in_a_controller_file(tmp_path, capsys, synth_vtol, vtol):
    import json

    f = tmp_path / "c.json"
    synth_vtol.controller.with_plant(vtol).save(f)
    d = json.loads(f.read_text())
    d["gamma"] = -1.0
    f.write_text(json.dumps(d))
    t = time.perf_counter()
    assert main(["certify", str(f)]) == 2
    assert time.perf_counter() - t < 5
    assert "gamma: expected a positive finite L2-gain bound" in capsys.readouterr().err


def test_iteration_limit_is_a_failure_not_a_solution(vtol):
    """SCS stopped at its iteration limit returns "optimal_inaccurate"; that is where it gave up."""
    from lpvctrl.lmi.solvers import Inaccurate, solve
    from lpvctrl.lmi.synthesis import build_synthesis

    sp = build_synthesis(vtol)
    with pytest.raises(Inaccurate, match=r"minimise gamma: solver SCS stopped at its iteration limit \(50 iterations"):
        solve(sp.problem, "SCS", label="minimise gamma", max_iters=50)


@pytest.mark.slow
def test_infeasible_plant_gives_the_solvers_words(tmp_path, capsys):
    """VTOL with no control input (B2 = 0) and unstable open-loop modes: no controller exists."""
    d = raw("vtol")
    del d["matrices"]["B_a2"]
    f = tmp_path / "nocontrol.toml"
    f.write_text(to_toml(d))
    out = tmp_path / "c.json"
    assert main(["synth", str(f), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "solver SDPA reports the LMIs infeasible (solver says: phase.value  = pdINF" in err
    assert err.count("\n") == 1 and not out.exists()
