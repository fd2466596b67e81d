"""A plant of one's own, end to end from the CLI alone (issue 20): a plant file written here, naming
no example and copying none, through synth, certify, simulate --agents 20, campaign and falsify;
three hostile plants refused before any solver with the diagnosis named; renamed copies of the
robots' physical plant files accepted by their robots, by content."""

from __future__ import annotations

import json
import re
import textwrap

import numpy as np
import pytest

import lpvctrl
from lpvctrl.app.cli import main

#: a mass-spring-damper agent of our own: p' = v, v' = -2 p - c v + u + w, c in [0.1, 0.6]
#: scheduling its damping; tau(c) = 0.02 + 0.1 c; each agent measures p; rings of 6
OWN = textwrap.dedent("""\
    format = "lpvctrl-plant/1"
    name = "spring_cart"
    description = "test plant: a spring cart scheduled on its damping"
    [dimensions]
    n = 2
    nw = 1
    nu = 1
    nz = 2
    ny = 1
    [parameters]
    names = ["damping"]
    lower = [0.1]
    upper = [0.6]
    rate = [0.3]
    [delay]
    tau0 = 0.02
    grad = [0.1]
    tau_bar = 0.08
    [patterns]
    circulant = {N = 6}
    [schedule]
    kind = "sine"
    offset = [0.35]
    amplitude = [0.25]
    omega = [0.8]
    switch_period = 0.4
    [matrices.A_a1]
    const = [[0.0, 1.0], [-2.0, 0.0]]
    damping = [[0.0, 0.0], [0.0, -1.0]]
    [matrices.B_a1]
    const = [[0.0], [1.0]]
    [matrices.B_a2]
    const = [[0.0], [1.0]]
    [matrices.C_a11]
    const = [[1.0, 0.0], [0.0, 0.0]]
    [matrices.C_b12]
    const = [[1.0, 0.0], [0.0, 0.0]]
    [matrices.D_a12]
    const = [[0.0], [0.2]]
    [matrices.C_a21]
    const = [[1.0, 0.0]]
    """)


def _write(path, text):
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    """(plant file, controller file, its JSON) of the one synthesis of this module, from the CLI."""
    d = tmp_path_factory.mktemp("own")
    plant = _write(d / "spring_cart.toml", OWN)
    ctrl = d / "spring_cart.json"
    assert main(["synth", plant, "--out", str(ctrl), "--quiet"]) == 0
    return plant, str(ctrl), json.loads(ctrl.read_text())


def test_synth_and_certify_from_the_cli(own, capsys):
    plant_file, ctrl_file, data = own
    cert = data["info"]["certificate"]
    assert cert["passed"] and cert["coverage"]["region"] == "whole box"
    assert cert["coverage"]["lower"] == [0.1] and cert["coverage"]["upper"] == [0.6]
    capsys.readouterr()
    assert main(["certify", ctrl_file]) == 0
    out = capsys.readouterr().out
    assert "certificate: PASSED" in out and "damping in [0.1, 0.6]" in out
    # a second, independent number: the frozen loops' H-inf peak is a lower bound of any true gamma
    from lpvctrl.campaign.falsify import frozen_peak

    p, c = lpvctrl.load_plant(plant_file), lpvctrl.load_controller(ctrl_file)
    assert 0 < frozen_peak(p, c)["peak"] <= c.gamma * (1 + 1e-6)


def test_simulate_20_agents_on_the_plant_files_schedule(own, tmp_path, capsys):
    plant_file, ctrl_file, data = own
    run = tmp_path / "run.npz"
    assert main(["simulate", plant_file, "--controller", ctrl_file, "--agents", "20", "--duration", "3",
                 "--initial", "zero", "--disturbance", "pulse:0.5:0:1", "--out", str(run), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "damping = 0.35 + 0.25 sin(0.8 t)" in out
    # the run says what its certificate covers and that it stayed inside, and compares the gain
    assert "covers: box: damping in [0.1, 0.6]" in out and "this run: inside the certificate" in out
    assert f"<= gamma {data['info']['certificate']['gamma_certified']:.4g}" in out
    from lpvctrl.netsim.network import load_run

    res = load_run(run)
    assert res.x.shape[1] == 20 and res.meta["switch_period"] == 0.4
    # the plant file's rho(t), sample by sample
    np.testing.assert_allclose(res.rho_common[:, 0], 0.35 + 0.25 * np.sin(0.8 * res.t), atol=1e-12)
    # inside the certificate's coverage (zero initial state, the plant's delay, rho in the box and
    # rate bound): the run's gain is bounded by the certified gamma
    assert 0 < res.gain <= data["gamma"]
    cv = res.meta["certificate_coverage"]  # the verdict is in the run file too
    assert cv["inside"] and cv["bounded"] and cv["gain"] == pytest.approx(res.gain)


def test_schedule_option_overrides_and_is_checked(own, tmp_path, capsys):
    plant_file, ctrl_file, _ = own
    run = tmp_path / "c.npz"
    assert main(["simulate", plant_file, "--controller", ctrl_file, "--duration", "0.5", "--schedule", "constant",
                 "--out", str(run), "--quiet"]) == 0
    from lpvctrl.netsim.network import load_run

    np.testing.assert_allclose(load_run(run).rho_common[:, 0], 0.35)  # the box's centre
    fast = '{kind = "ramp", start = [0.1], end = [0.6], duration = 1.0}'  # 0.5 / s > 0.3 / s
    assert main(["simulate", plant_file, "--controller", ctrl_file, "--duration", "0.5", "--schedule", fast,
                 "--out", str(tmp_path / "f.npz"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--schedule" in err and "rate bound 0.3" in err and not (tmp_path / "f.npz").exists()


def _spec(d, ctrl_file, engine="netsim", extra="", grid='schedule = ["plant", "random"]', fixed=""):
    return _write(d / "spec.toml", textwrap.dedent(f"""\
        format = "lpvctrl-campaign/1"
        name = "own"
        engine = "{engine}"
        plant = "spring_cart.toml"
        controller = "{ctrl_file}"
        gamma_certified = "controller"
        {extra}
        [grid]
        {grid}
        [fixed]
        {fixed}
        """))


def test_campaign_spec_that_cannot_run_is_refused_before_the_store(own, tmp_path, capsys):
    plant_file, ctrl_file, _ = own
    _write(tmp_path / "spring_cart.toml", OWN)
    # the paper's published gains are for the paper's plants, found by content: not for this one
    spec = _spec(tmp_path, "published")
    assert main(["campaign", spec, "--out", str(tmp_path / "r.zarr")]) == 2
    assert "controller:" in capsys.readouterr().err and not (tmp_path / "r.zarr").exists()
    spec = _spec(tmp_path, ctrl_file, grid='schedule = ["plant", "{kind = \\"constant\\", value = [0.9]}"]')
    assert main(["campaign", spec, "--out", str(tmp_path / "r.zarr")]) == 2
    assert "schedule" in capsys.readouterr().err and not (tmp_path / "r.zarr").exists()
    # a physics engine whose robot cannot run this plant's controller
    pytest.importorskip("mujoco")
    spec = _spec(tmp_path, ctrl_file, engine="python:sim.campaign:physics_task", grid='seed = [0]',
                 fixed='robot = "unicycle"')
    assert main(["campaign", spec, "--out", str(tmp_path / "r.zarr")]) == 2
    err = capsys.readouterr().err
    assert "robot 'unicycle'" in err and "dimensions." in err and not (tmp_path / "r.zarr").exists()


@pytest.mark.integration  # starts Dask workers
def test_campaign_with_two_workers_and_falsify(own, tmp_path, capsys):
    plant_file, ctrl_file, data = own
    _write(tmp_path / "spring_cart.toml", OWN)
    spec = _spec(tmp_path, ctrl_file, fixed='agents = 20\nduration = 2.0\ninitial = "zero"\nwidth = 1.0')
    store = tmp_path / "r.zarr"
    assert main(["campaign", spec, "--out", str(store), "--workers", "2", "--quiet"]) == 0
    assert "2 ok" in capsys.readouterr().out
    import xarray as xr

    ds = xr.open_zarr(store, consolidated=False)
    assert (ds["status"].values == 0).all() and (ds["covered"].values == 1).all()
    assert np.all(ds["ratio"].values <= data["gamma"])  # covered runs stay under the certified gamma
    # every scenario failing is an error, not a success (step 1 s does not resolve tau_bar = 0.08 s)
    bad = _spec(tmp_path, ctrl_file, fixed="duration = 1.0\nstep = 1.0")
    assert main(["campaign", bad, "--out", str(tmp_path / "bad.zarr"), "--workers", "1", "--quiet"]) == 1
    assert "all 2 scenarios run failed" in capsys.readouterr().err
    f = tmp_path / "f.json"
    assert main(["falsify", plant_file, "--controller", ctrl_file, "--budget", "6", "--workers", "1",
                 "--duration", "4", "--gamma", "controller", "--out", str(f), "--quiet"]) == 0
    res = json.loads(f.read_text())
    assert 0 < res["gamma_found"] <= data["gamma"] and not res["counterexample"]


# ------------------------------------------------------------------ hostile plants
def _hostile(A, B, C, tau_bar=0.1):
    return textwrap.dedent(f"""\
        format = "lpvctrl-plant/1"
        name = "hostile"
        [dimensions]
        n = 2
        nw = 1
        nu = 1
        nz = 1
        ny = 1
        [parameters]
        names = ["r"]
        lower = [0.0]
        upper = [1.0]
        rate = [1.0]
        [delay]
        tau0 = 0.0
        grad = [0.0]
        tau_bar = {tau_bar}
        [patterns]
        circulant = {{N = 5}}
        [matrices.A_a1]
        const = {A}
        [matrices.B_a1]
        const = [[1.0], [1.0]]
        [matrices.B_a2]
        const = {B}
        [matrices.C_a11]
        const = [[1.0, 1.0]]
        [matrices.C_b12]
        const = [[1.0, 0.0]]
        [matrices.D_a12]
        const = [[0.1]]
        [matrices.C_a21]
        const = {C}
        """)


HOSTILE = {
    # the unstable mode x1' = x1 gets no input
    "not stabilisable": (_hostile("[[1.0, 0.0], [0.0, -1.0]]", "[[0.0], [1.0]]", "[[1.0, 1.0]]"),
                         r"\(A, B2\) is not stabilisable at r = 0, lambda = 0: the mode at eigenvalue 1 "),
    # the unstable mode x1' = x1 is not measured
    "not detectable": (_hostile("[[1.0, 0.0], [0.0, -1.0]]", "[[1.0], [1.0]]", "[[0.0, 1.0]]"),
                       r"\(C2, A\) is not detectable at r = 0, lambda = 0: the mode at eigenvalue 1 "),
    # an oscillator (|eig| = 1 rad/s) with a delay bound of 10^6 s
    "tau_bar": (_hostile("[[0.0, 1.0], [-1.0, -0.5]]", "[[0.0], [1.0]]", "[[1.0, 0.0]]", tau_bar=1e6),
                r"delay.tau_bar = 1e\+06 s is 1e\+06 times the delay-free plant's fastest time constant"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_plants_refused_before_the_solver(case, tmp_path, capsys, monkeypatch):
    import lpvctrl.synth.pipeline as pipeline

    def no_solver(*a, **k):
        raise AssertionError("a solver was called")

    monkeypatch.setattr(pipeline, "solve", no_solver)
    monkeypatch.setattr(pipeline, "build_synthesis", no_solver)
    text, pattern = HOSTILE[case]
    plant = _write(tmp_path / "hostile.toml", text)
    out = tmp_path / "h.json"
    assert main(["synth", plant, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(pattern, err), err
    assert "docs/plant-file.md" in err and not out.exists()


def test_likely_cause_names_the_near_failure():
    from lpvctrl.model.diagnose import check_plant, likely_cause
    from lpvctrl.model.plantfile import plant_from_dict
    import tomllib

    # 5000 x the time constant: under the refusal ceiling (1e4), past a tenth of it
    p = plant_from_dict(tomllib.loads(_hostile("[[0.0, 1.0], [-1.0, -0.5]]", "[[0.0], [1.0]]", "[[1.0, 0.0]]",
                                               tau_bar=5e3)))
    check_plant(p)
    assert likely_cause(p).startswith("likely the delay bound: delay.tau_bar = 5000 s")
    # nearly unreachable: B2 a hair away from the uncontrollable direction
    q = plant_from_dict(tomllib.loads(_hostile("[[1.0, 0.0], [0.0, -1.0]]", "[[1e-7], [1.0]]", "[[1.0, 1.0]]")))
    check_plant(q)
    assert "closest to failing: (A, B2) is not stabilisable" in likely_cause(q, {"delay_rate": "any"})


# ------------------------------------------------------------------ robots, by content
def _renamed(robot: str, weight: float) -> str:
    from lpvctrl.model.plantfile import example_path

    text = example_path(robot + "_physical").read_text()
    text = re.sub(r'^name = ".*"$', f'name = "my_{robot}"', text, count=1, flags=re.M)
    # a different performance weight on the control effort: D_a12 scaled
    head, tail = text.split("[matrices.D_a12]", 1)
    body, rest = tail.split("\n\n", 1) if "\n\n" in tail else (tail, "")
    body = re.sub(r"(0\.1|0\.01)\b", lambda m: repr(float(m.group(1)) * weight), body)
    return head + "[matrices.D_a12]" + body + ("\n\n" + rest if rest else "")


@pytest.mark.parametrize("robot", ["unicycle", "vtol"])
def test_renamed_physical_plant_has_the_robots_interface(robot, tmp_path):
    pytest.importorskip("mujoco")
    from sim.robots import get

    r = get(robot)
    p = lpvctrl.load_plant(_write(tmp_path / "mine.toml", _renamed(robot, 2.0)))
    ref = lpvctrl.load_plant(r.physical_plant)
    assert p.name == f"my_{robot}" and not np.allclose(p.parts["D_a12"], ref.parts["D_a12"])
    assert r.plant_role(p) == "physical" and p.design == ref.design
    # the paper plant is not the physical one, whatever its name says
    paper = lpvctrl.load_plant(r.plant)
    assert r.plant_role(paper) == "paper"
    # a different input matrix is another robot: refused, the field named
    bad = re.sub(r"(\[matrices\.B_a2\][^\n]*\nconst = \[\[)([-0-9.]+)", lambda m: m.group(1) + "3.0", _renamed(robot, 1.0))
    with pytest.raises(ValueError, match=r"matrices\.B_a2 differs"):
        r.plant_role(lpvctrl.load_plant(_write(tmp_path / "bad.toml", bad)))


@pytest.mark.slow  # synthesises both physical controllers for their hold and certifies them (2 min, ~15-35 min)
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("robot", ["unicycle", "vtol"])
def test_renamed_physical_copy_synthesised_without_flags_runs_inside_its_envelope(robot, tmp_path):
    pytest.importorskip("mujoco")
    from sim.closedloop import load_controller_for, run_scenario

    plant = _write(tmp_path / "mine.toml", _renamed(robot, 2.0))
    out = tmp_path / "mine.json"
    assert main(["synth", plant, "--out", str(out), "--quiet"]) == 0
    ctrl, p = load_controller_for(robot, out)
    assert p.name == f"my_{robot}"
    tr = run_scenario(robot, ctrl, None, 4.0, plant=p)
    assert tr.envelope["inside"], tr.envelope["left"]
    # the same plant synthesised with the old default (--delay-rate grad, so without the file's hold)
    # is refused, the field named
    out2 = tmp_path / "grad.json"
    assert main(["synth", plant, "--out", str(out2), "--quiet", "--delay-rate", "grad", "--hold", "none"]) == 0
    with pytest.raises(ValueError, match=r"coverage\.delay_rate.*design\.delay_rate = 'any'"):
        load_controller_for(robot, out2)


# ------------------------------------------------------------------ the [schedule] and [design] tables
def _with(table: str) -> str:
    return OWN.replace("[schedule]\nkind = \"sine\"\noffset = [0.35]\namplitude = [0.25]\nomega = [0.8]\n"
                       "switch_period = 0.4\n", table)


def _load(text, tmp_path):
    return lpvctrl.load_plant(_write(tmp_path / "p.toml", text))


@pytest.mark.parametrize("table, pattern", [
    ('[schedule]\nkind = "sine"\noffset = [0.35]\namplitude = [0.25]\nomgea = [0.8]\n',
     r"schedule\.omgea: unknown key; did you mean 'omega'\?"),
    ('[schedule]\nkind = "wave"\n', r"schedule\.kind: expected one of"),
    ('[schedule]\nkind = "constant"\nvalue = [0.9]\n', r"'damping' would range over \[0\.9, 0\.9\], outside the box"),
    ('[schedule]\nkind = "sine"\noffset = [0.35]\namplitude = [0.25]\nomega = [2.0]\n',
     r"change at up to 0\.5 per s, above its rate bound 0\.3"),
    ('[schedule]\nkind = "constant"\nswitch_period = 0\n', r"schedule\.switch_period: expected a positive"),
    ('[design]\ndelay_rate = "fast"\n', r"design\.delay_rate: expected 'grad', 'any' or a bound"),
    ('[design]\nmismatch = [0.1, 0.2]\n', r"design\.mismatch: expected 1 numbers"),
    ('[design]\ncontroller_rho = "common"\n', r"design\.controller_rho: only meaningful with design\.mismatch"),
    ('[design]\nhold_perod = 0.01\n', r"design\.hold_perod: unknown key; did you mean 'hold_period'\?"),
])
def test_schedule_and_design_tables_are_checked(table, pattern, tmp_path):
    with pytest.raises(ValueError, match=pattern):
        _load(_with(table), tmp_path)


def test_schedule_kinds_stay_in_the_box_and_rate_bounds(tmp_path):
    from lpvctrl.netsim.signals import plant_schedule

    t = np.linspace(0.0, 40.0, 8001)
    (tmp_path / "rho.csv").write_text("# t, damping\n0, 0.1\n1, 0.3\n3, 0.6\n")
    cases = {
        "random": ('[schedule]\nkind = "random"\nseed = 3\nperiod = 0.5\nhorizon = 60\n', None),
        "ramp": ('[schedule]\nkind = "ramp"\nstart = [0.6]\nend = [0.1]\nduration = 2.0\n',
                 lambda t: np.clip(0.6 - 0.25 * t, 0.1, 0.6)),
        "samples": ('[schedule]\nkind = "samples"\nfile = "rho.csv"\n', lambda t: np.interp(t, [0, 1, 3], [0.1, 0.3, 0.6])),
        "default": ("", lambda t: 0.35 + 0.25 * np.sin(t)),  # omega = min(1, 0.3 / 0.25) = 1
    }
    for kind, (table, closed_form) in cases.items():
        p = _load(_with(table), tmp_path)
        sch = plant_schedule(p)
        sch.check(p.box, t)  # inside the box and the rate bound (raises otherwise)
        r, d = sch.sample(t)
        if closed_form is not None:
            np.testing.assert_allclose(r[:, 0], closed_form(t), atol=1e-12, err_msg=kind)
        # the derivative is the slope of rho: difference quotients against drho at the midpoints,
        # on the steps with no kink (drho the same at both ends)
        fd = np.diff(r[:, 0]) / np.diff(t)
        dm = sch.sample(0.5 * (t[1:] + t[:-1]))[1][:, 0]
        ok = np.abs(np.diff(d[:, 0])) < 1e-2
        assert ok.mean() > 0.9
        np.testing.assert_allclose(fd[ok], dm[ok], atol=1e-5, err_msg=kind)
    assert _load(_with(""), tmp_path).schedule is None  # the default is derived, not stored
    same = plant_schedule(_load(_with('[schedule]\nkind = "random"\nseed = 3\n'), tmp_path)).sample(t)[0]
    again = plant_schedule(_load(_with('[schedule]\nkind = "random"\nseed = 3\n'), tmp_path)).sample(t)[0]
    assert np.array_equal(same, again)  # seeded


def test_tables_do_not_change_the_plant_hash(tmp_path):
    from lpvctrl.model.plantfile import plant_sha256

    a = _load(OWN, tmp_path)
    b = _load(_with('[schedule]\nkind = "constant"\n[design]\ndelay_rate = "any"\nhold_period = 0.01\n'), tmp_path)
    assert plant_sha256(a) == plant_sha256(b)
    assert b.design.delay_rate == "any" and b.design.hold_period == 0.01 and b.design.declared == (
        "delay_rate", "hold_period")


# ------------------------------------------------------------------ the tutorial, as written
DOCS = __import__("pathlib").Path(__file__).resolve().parents[1] / "docs"
#: smaller runs than the tutorial's (the commands are otherwise taken as written)
SMALL = {"--duration 10": "--duration 1", "--budget 200": "--budget 6", "--workers 2 --gamma": "--workers 1 --gamma"}


def _tutorial_commands() -> list[list[str]]:
    import shlex

    text = (DOCS / "tutorial-own-plant.md").read_text()
    out = []
    for line in re.findall(r"^\$ (lpvctrl .*)$", text, flags=re.M):
        for a, b in SMALL.items():
            line = line.replace(a, b)
        out.append(shlex.split(line)[1:])
    return out


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory, request):
    """The tutorial's work folder after its first command (the synthesis)."""
    d = tmp_path_factory.mktemp("work")
    (d / "damped_agent.toml").write_text((DOCS / "damped_agent.toml").read_text())
    spec = (DOCS / "damped_agent_campaign.toml").read_text()
    (d / "damped_agent_campaign.toml").write_text(spec.replace("duration = 10.0", "duration = 1.0")
                                                  .replace("draws = 4", "draws = 1"))
    cmds = _tutorial_commands()
    assert [c[0] for c in cmds] == ["synth", "certify", "simulate", "simulate", "campaign", "campaign-report",
                                    "falsify"]
    mp = pytest.MonkeyPatch()
    mp.chdir(d)
    request.addfinalizer(mp.undo)
    assert main(cmds[0] + ["--quiet"]) == 0
    return d, cmds


def test_tutorial_commands(tutorial, capsys):
    d, cmds = tutorial
    data = json.loads((d / "damped_agent.json").read_text())
    # the numbers the tutorial quotes
    assert data["gamma"] == pytest.approx(0.2026, abs=5e-4)
    assert data["info"]["certificate"]["gamma_claimed"] == pytest.approx(0.2342, abs=5e-4)
    for cmd in cmds[1:4]:
        assert main(cmd + (["--quiet"] if cmd[0] == "simulate" else [])) == 0, cmd
    out = capsys.readouterr().out
    assert "certificate: PASSED" in out and "c = 0.6 + 0.4 sin(0.5 t)" in out
    from lpvctrl.netsim.network import load_run

    run = load_run(d / "run20.npz")
    assert run.x.shape[1] == 20 and run.gain <= data["gamma"]
    ramp = load_run(d / "ramp20.npz")  # c from 0.2 to 1.0 over 2 s, then held
    np.testing.assert_allclose(ramp.rho_common[:, 0], np.clip(0.2 + 0.4 * ramp.t, 0.2, 1.0), atol=1e-12)


@pytest.mark.integration  # starts Dask workers
def test_tutorial_campaign_and_falsifier(tutorial, capsys):
    d, cmds = tutorial
    for cmd in cmds[4:]:
        assert main(cmd + (["--quiet"] if cmd[0] in ("campaign", "falsify") else [])) == 0, cmd
    assert "6 ok" in capsys.readouterr().out
    assert (d / "report" / "summary.md").is_file()
    res = json.loads((d / "falsify.json").read_text())
    assert res["gamma_found"] <= res["gamma_certified"] and not res["counterexample"]


def test_names_are_labels(own, tmp_path, capsys):
    """A plant named like an example gets its own file's schedule and not the paper's gains; an
    example's data under another name gets them (found by content)."""
    plant_file, ctrl_file, _ = own
    fake = _write(tmp_path / "vtol.toml", OWN.replace('name = "spring_cart"', 'name = "vtol"'))
    run = tmp_path / "r.npz"
    assert main(["simulate", fake, "--controller", ctrl_file, "--duration", "0.2", "--out", str(run), "--quiet"]) == 0
    assert "damping = 0.35 + 0.25 sin(0.8 t)" in capsys.readouterr().out
    assert main(["simulate", fake, "--duration", "0.2", "--out", str(run), "--quiet"]) == 2  # --controller published
    assert "published gains are for its two example plants only" in capsys.readouterr().err
    from lpvctrl.model.plantfile import example_path

    mine = _write(tmp_path / "mine.toml", example_path("unicycle").read_text().replace('name = "unicycle"',
                                                                                        'name = "mine"'))
    assert main(["simulate", mine, "--duration", "0.2", "--out", str(run), "--quiet"]) == 0
    assert "rho1 = 0 + 5 sin(1 t); rho2 = 0 + 1 abs_cos(5 t); switching redrawn every 0.1 s" in capsys.readouterr().out
