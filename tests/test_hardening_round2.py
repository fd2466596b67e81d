"""Issue 22 (hardening, round 2): absurd-but-finite values, reserved names, control characters,
encodings and counts refused at the door with one line naming the field (exit 2); the contract
table is docs/hardening.md. Signals, store integrity, trusted records and the cache lock have
their own files (tests/test_hardening_round2_*.py)."""

import json
import math

import numpy as np
import pytest

from lpvctrl.app.cli import main
from lpvctrl.model.plantfile import example_path, load_plant


def plant_file(tmp_path, old: str, new: str, name: str = "p.toml") -> str:
    """The unicycle example with one text replacement (which must occur), written to tmp_path."""
    text = example_path("unicycle").read_text()
    assert old in text
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return str(p)


def refused(capsys, argv, pattern: str) -> str:
    """lpvctrl ARGV exits 2 with one line on stderr matching ``pattern``."""
    import re

    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert re.search(pattern, err), err
    return err


# -- item 8: a parameter named 'const' doubled the constant part ----------------------------------
def test_reserved_parameter_name_const(tmp_path, capsys):
    p = plant_file(tmp_path, 'names = ["rho1", "rho2"]', 'names = ["const", "rho2"]')
    with pytest.raises(ValueError, match=r"parameters\.names\[0\]: 'const' is reserved"):
        load_plant(p)
    refused(capsys, ["synth", p, "--out", str(tmp_path / "c.json")], r"'const' is reserved")
    assert not (tmp_path / "c.json").exists()


# -- item 12: magnitudes that overflow ---------------------------------------------------------------
@pytest.mark.parametrize("old,new,field", [
    ("upper = [5.0, 1.0]", "upper = [1e308, 1.0]", r"parameters\.upper\[0\]: .*got 1e\+308"),
    ("lambda_range = [0.0, 2.0]", "lambda_range = [0.0, 1e308]", r"patterns\.lambda_range\[1\]: .*got 1e\+308"),
    ("tau_bar = 0.09", "tau_bar = 1e300", r"delay\.tau_bar: .*got 1e\+300"),
    ("tau_bar = 0.09", "tau_bar = " + "9" * 400, r"delay\.tau_bar: .*got an integer of 400 digits"),
])
def test_plant_magnitudes_refused(tmp_path, old, new, field):
    p = plant_file(tmp_path, old, new)
    with pytest.raises(ValueError, match=field) as exc:
        load_plant(p)
    assert "magnitude at most 1e+12" in str(exc.value)


def test_plant_matrix_entry_1e308_refused(tmp_path, capsys):
    text = example_path("unicycle").read_text()
    i = text.index("[matrices.A_a1]") if "[matrices.A_a1]" in text else None
    assert i is not None, "the unicycle example names its A_a1 part"
    j = text.index("const", i)
    k = text.index("[[", j)
    p = tmp_path / "p.toml"
    p.write_text(text[:k] + "[[1e308, " + text[k + 2:])
    refused(capsys, ["synth", str(p), "--out", str(tmp_path / "c.json")], r"matrices\.A_a1\.const\[0\]\[0\]: .*magnitude")


def test_delay_margin_1e308_names_the_option(capsys):
    refused(capsys, ["delay-margin", "--A", "[[1e308, 0], [0, -1]]", "--Ad", "[[-1, 0], [0, -1]]"],
            r"--A\[0\]\[0\]: expected a number of magnitude at most")


# -- item 15: names with control characters or 100 000 characters, BOM, 5001-digit integers ------
@pytest.mark.parametrize("name,why", [
    ("bad\\nname", "control character"), ("bad\\u0000name", "control character"),
    ("x" * 100_000, "at most 200 characters"), ("   ", "non-empty"),
])
def test_plant_name_refused(tmp_path, name, why):
    p = plant_file(tmp_path, 'name = "unicycle"', f'name = "{name}"')
    with pytest.raises(ValueError, match=r"name: .*" + why):
        load_plant(p)


def test_parameter_and_pattern_names_checked(tmp_path):
    p = plant_file(tmp_path, 'names = ["rho1", "rho2"]', 'names = ["rho1", "rho\\u0007"]')
    with pytest.raises(ValueError, match=r"parameters\.names\[1\]: .*control character"):
        load_plant(p)
    p = plant_file(tmp_path, 'names = ["ring (sigma=1)"', 'names = ["ring\\r"', "q.toml")
    with pytest.raises(ValueError, match=r"patterns\.names\[0\]: .*control character"):
        load_plant(p)


def test_controller_and_spec_names_checked(tmp_path, synth_unicycle):
    from lpvctrl.campaign.spec import spec_from_dict
    from lpvctrl.model.controller import Controller

    d = synth_unicycle.controller.to_dict()
    for field, value in (("plant", "uni\ncycle"), ("plant", "u" * 100_000)):
        bad = dict(d, **{field: value})
        with pytest.raises(ValueError, match=r"controller file c\.json: plant: expected (printable|a name of at most)"):
            Controller.from_dict(bad, source="c.json")
    with pytest.raises(ValueError, match=r"spec <dict>: name: expected printable characters"):
        spec_from_dict({"format": "lpvctrl-campaign/1", "name": "a\x00b", "plant": "vtol"})


def test_plant_file_with_bom_accepted(tmp_path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + example_path("unicycle").read_bytes())
    assert load_plant(p).name == load_plant("unicycle").name


def test_controller_with_5001_digit_integer_names_the_file(tmp_path, synth_unicycle):
    from lpvctrl.model.controller import load_controller

    d = synth_unicycle.controller.to_dict()
    d.pop("content_sha256", None)
    text = json.dumps(d).replace('"gamma": ', '"gamma": ' + "1" * 5001 + ", \"x\": ", 1)
    p = tmp_path / "c.json"
    p.write_text(text)
    with pytest.raises(ValueError, match=r"controller file .*c\.json: not valid JSON"):
        load_controller(p)
    d["lower"][0] = int("9" * 400)  # parsed as an int, beyond the float range
    p.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=r"controller file .*c\.json: .*lower\[0\]: .*400 digits"):
        load_controller(p)


def test_controller_with_bom_accepted(tmp_path, synth_unicycle):
    from lpvctrl.model.controller import load_controller

    p = tmp_path / "c.json"
    p.write_bytes(b"\xef\xbb\xbf" + json.dumps(synth_unicycle.controller.to_dict()).encode())
    assert load_controller(p).gamma == synth_unicycle.controller.gamma


def test_campaign_spec_bom_accepted(tmp_path):
    from lpvctrl.campaign.spec import load_spec

    p = tmp_path / "s.toml"
    p.write_bytes(b"\xef\xbb\xbf" + b'format = "lpvctrl-campaign/1"\nname = "s"\nplant = "unicycle"\n')
    assert load_spec(p).name == "s"
    p.write_bytes(b'format = "lpvctrl-campaign/1"\nname = "s"\nplant = "unicycle"\nx = ' + b"1" * 5001 + b"\n")
    with pytest.raises(ValueError, match=r"spec .*s\.toml: not valid TOML"):
        load_spec(p)


# -- items 9 and 11: NaN / inf / 1e308 options -------------------------------------------------------
@pytest.mark.parametrize("argv,pattern", [
    (["simulate", "vtol", "--duration", "1e308", "--out", "{d}/r.npz"], r"--duration: .*integration steps"),
    (["simulate", "vtol", "--duration", "nan", "--out", "{d}/r.npz"], r"--duration: expected a finite number"),
    (["simulate", "vtol", "--disturbance", "pulse:nan", "--out", "{d}/r.npz"], r"pulse\.amplitude: expected a finite"),
    (["simulate", "vtol", "--disturbance", "step:1:inf", "--out", "{d}/r.npz"], r"step\.t_on: expected a finite"),
    (["simulate", "vtol", "--disturbance", "pulse:1e300", "--out", "{d}/r.npz"], r"pulse\.amplitude: .*magnitude"),
    (["certify", "--published", "unicycle", "--at-gamma", "inf"], r"--at-gamma: expected a finite number"),
    (["delay-margin", "--A", "[[-1]]", "--Ad", "[[0]]", "--hi", "nan"], r"--hi: expected a finite number"),
])
def test_simulate_and_options_refuse_nonfinite(tmp_path, capsys, argv, pattern):
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    refused(capsys, argv, pattern)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv,pattern", [
    (["unicycle", "--published", "--push", "nan"], r"--push: expected a finite number"),
    (["unicycle", "--published", "--push", "1e308"], r"--push: expected a magnitude of at most"),
    (["vtol", "--published", "--gust", "nan"], r"--gust: expected a finite number"),
    (["unicycle", "--published", "--seconds", "1e9"], r"--seconds: expected a duration in"),
    (["unicycle", "--published", "--agents", "10000"], r"--agents: expected 2 to 1024 agents"),
    (["unicycle", "--published", "--jitter", "inf"], r"--jitter: expected a finite number"),
])
def test_closedloop_refuses_at_the_door(tmp_path, capsys, monkeypatch, argv, pattern):
    import re

    from sim import closedloop

    monkeypatch.chdir(tmp_path)
    rc = closedloop.main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and re.search(pattern, err), err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.parametrize("argv,pattern", [
    (["unicycle", "--controller", "published", "--seconds", "1e9", "--out", "{d}/v.mp4"], r"--seconds: expected"),
    (["unicycle", "--controller", "published", "--agents", "10000", "--out", "{d}/v.mp4"], r"--agents: expected 2 to"),
    (["unicycle", "--controller", "published", "--visual-gain", "nan", "--out", "{d}/v.mp4"], r"--visual-gain: expected a finite"),
])
def test_render_refuses_sizes_before_the_physics(tmp_path, capsys, argv, pattern):
    import re

    from sim import render

    rc = render.main([a.replace("{d}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and re.search(pattern, err), err
    assert not list(tmp_path.iterdir())


def test_physics_memory_estimate():
    from sim._cli import check_physics_run

    check_physics_run(5, 12.0)
    with pytest.raises(ValueError, match=r"--seconds/--agents: .* GB, above the limit"):
        check_physics_run(256, 3600.0)  # 256 agents x 360 000 periods x 64 float64 = 47 GB


# -- item 10: a diverging physics loop is one line --------------------------------------------------
def test_closedloop_divergence_is_one_line(tmp_path, capsys, monkeypatch):
    from lpvctrl.paper.published import published_controller
    from sim import closedloop

    import lpvctrl

    # with its plant embedded, as lpvctrl synth writes a file (a bare one is matched to a plant by content)
    ctrl = published_controller("vtol").with_plant(lpvctrl.load_plant("vtol"))
    d = ctrl.to_dict()
    # (x200: the rig's rotor lag smooths the forces, so x50 now diverges only at 3.6 s)
    d["gains"] = {k: (200.0 * np.asarray(v)).tolist() for k, v in d["gains"].items()}
    d.pop("content_sha256", None)
    p = tmp_path / "x200.json"
    p.write_text(json.dumps(d))
    monkeypatch.chdir(tmp_path)
    rc = closedloop.main(["vtol", "--controller", str(p), "--agents", "3", "--seconds", "2"])  # MuJoCo: bad QACC at 1.1 s
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert err and "diverged" in err[-1] and "Traceback" not in "\n".join(err), err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


# -- item 4: the synthesis size check before the grid is built --------------------------------------
def test_huge_grid_refused_before_it_is_built(tmp_path, capsys, monkeypatch):
    import lpvctrl.model.plant as plant_mod

    built = []
    real = plant_mod.ParameterBox.grid
    monkeypatch.setattr(plant_mod.ParameterBox, "grid", lambda self, k: built.append(k) or real(self, k))
    refused(capsys, ["synth", "vtol", "--mode", "grid", "--grid", "100000000", "--out", str(tmp_path / "v.json")],
            r"synthesis for plant 'vtol': .* GB, above the limit")
    assert built == [] and not list(tmp_path.iterdir())


def test_parameter_grid_has_a_point_limit(unicycle):
    from lpvctrl.model.plant import MAX_GRID_POINTS

    assert unicycle.box.grid(3).shape == (9, 2)
    with pytest.raises(ValueError, match=r"grid: 1001 x 1001 = 1002001 points, more than the limit"):
        unicycle.box.grid(1001)
    assert MAX_GRID_POINTS == 10**6


# -- item 13: output locations and the cache folder checked before the work ----------------------
def test_cache_dir_that_is_a_file_is_named(tmp_path, monkeypatch):
    import lpvctrl.synth.pipeline as pipeline
    from lpvctrl.synth.cache import cached_synthesis

    f = tmp_path / "afile"
    f.write_text("")
    monkeypatch.setenv("LPVCTRL_CACHE_DIR", str(f))
    monkeypatch.setattr(pipeline, "synthesize", lambda *a, **k: pytest.fail("work started before the check"))
    with pytest.raises(ValueError, match=r"\$LPVCTRL_CACHE_DIR: expected a directory, got the existing file"):
        cached_synthesis("unicycle")


@pytest.mark.parametrize("make,pattern", [
    (lambda d: (d / "loop").symlink_to(d / "loop") or d / "loop" / "c.json", r"symbolic link that cannot be followed"),
    (lambda d: (d / "self.json").symlink_to(d / "self.json") or d / "self.json", r"symbolic link loop"),
    (lambda d: d / ("x" * 300 + ".json"), r"is 305 bytes long; expected at most 241"),
    (lambda d: d / ("x" * 240 + ".json"), r"is 245 bytes long; expected at most 241"),  # its temp file would not fit
    (lambda d: str(d / "a\0b.json"), r"expected a file name without a NUL character"),
])
def test_out_paths_refused_before_the_work(tmp_path, capsys, make, pattern):
    out = make(tmp_path)
    refused(capsys, ["synth", "unicycle", "--out", str(out), "--quiet"], "--out: .*" + pattern)


def test_out_name_at_the_limit_is_written(tmp_path):
    from lpvctrl.atomic import atomic_output, check_output_path

    out = tmp_path / ("x" * 236 + ".json")  # 241 bytes: the temp file's 14 more make 255
    check_output_path(out, "--out", (".json",))
    with atomic_output(out) as tmp:
        tmp.write_text("{}")
    assert out.read_text() == "{}"


# -- item 16: a cross-check above the box value is a failed check, never [ok] ---------------------
def test_inconsistent_cross_check_fails(monkeypatch, synth_unicycle, unicycle):
    import lpvctrl.certify.certificate as C

    assert C.cross_check(10.4997, 10.2).passed and C.cross_check(10.4997, 11.4).passed  # within 10 %
    bad = C.cross_check(10.4997, 29.2844)
    assert not bad.passed and "inconsistent" in bad.detail and bad.margin < 0

    answers = {("box", "CLARABEL", "reduced"): 10.4997, ("grid", "CLARABEL", "reduced"): 29.2844,
               ("grid", "CLARABEL", "schur"): 29.2844, ("grid", "SDPA", "reduced"): 29.2844}
    tried = []

    def fake(plant, ctrl, pts, gamma_claim, solver, *, region="grid", name="analysis", **opts):
        key = (region, solver, opts.get("form", "reduced"))
        tried.append(key)
        g = answers[key]
        return C.Check(name, True, 1.0, f"gamma {g}"), g

    ok = C.Check("frozen_spectrum", True, 1.0, "stable")
    monkeypatch.setattr(C, "_check_analysis", fake)
    monkeypatch.setattr(C, "frozen_checks", lambda *a, **k: (ok, C.Check("frozen_hinf", True, 0.0, "", {"peak": 1.0, "at": None})))
    cert = C.certify(unicycle, synth_unicycle.controller, gamma_claim=None)
    # retried in Theta_het's form, then with another solver
    assert tried == [("box", "CLARABEL", "reduced"), ("grid", "CLARABEL", "reduced"), ("grid", "CLARABEL", "schur"),
                     ("grid", "SDPA", "reduced")]
    assert not cert.passed
    assert "[FAIL] cross_check" in cert.summary()
    answers[("grid", "SDPA", "reduced")] = 10.31  # the other solver agrees with the box: the retry's value is used
    cert = C.certify(unicycle, synth_unicycle.controller, gamma_claim=None)
    assert cert.passed and cert.gamma_grid == 10.31
    assert "retried with SDPA: CLARABEL gave 29.2844" in cert.summary()
    answers[("grid", "CLARABEL", "schur")] = 10.4991  # Theta_het's form agrees: no other solver is asked
    tried.clear()
    cert = C.certify(unicycle, synth_unicycle.controller, gamma_claim=None)
    assert cert.passed and cert.gamma_grid == 10.4991 and ("grid", "SDPA", "reduced") not in tried
    assert "retried in Theta_het's form: CLARABEL gave 29.2844" in cert.summary()


# -- item 17: one process fills a cache entry, the others wait and read it ------------------------
def test_cache_fill_is_locked(tmp_path, monkeypatch, synth_unicycle):
    import dataclasses
    import functools
    import threading
    import time

    import lpvctrl.synth.pipeline as pipeline
    from lpvctrl.synth.cache import cached_synthesis

    calls = []

    @functools.wraps(pipeline.synthesize)
    def slow(plant, **options):
        calls.append(1)
        time.sleep(1.0)
        return dataclasses.replace(synth_unicycle)

    monkeypatch.setattr(pipeline, "synthesize", slow)
    hits = []
    threads = [threading.Thread(target=lambda: hits.append(cached_synthesis("unicycle", tmp_path, mode="vertex")[2]))
               for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(calls) == 1 and sorted(hits) == [False, True, True]
    assert len(list(tmp_path.glob("unicycle-*.json"))) == 1  # (the lock file stays beside it: removing it races)
