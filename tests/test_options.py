"""The option types (lpvctrl.options) and the flags generated from them (lpvctrl.app.flags).

The shared flags of `lpvctrl synth`, `lpvctrl certify`, `lpvctrl simulate` and `python -m
sim.closedloop` must read the same everywhere (name, help, default); every option parses its
string forms, round-trips through JSON, and every cross-option rule is refused at construction
with a message naming the field. No solver runs here."""

import argparse
import json
import math
import re
from types import SimpleNamespace

import pytest

from lpvctrl.options import (ANY, GRAD, AnalysisOptions, CertificateKind, ControllerRho, DelayRate, Form,
                             Functional, Mode, Multiplier, OptionError, Region, SynthesisOptions, json_value,
                             parse_mismatch)


# ----------------------------------------------------------------------------- the --help comparison
def _subparser(name: str) -> argparse.ArgumentParser:
    from lpvctrl.app.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


@pytest.fixture(scope="module")
def parsers() -> dict:
    from sim.closedloop import build_parser

    return {"synth": _subparser("synth"), "certify": _subparser("certify"), "simulate": _subparser("simulate"),
            "sim.closedloop": build_parser()}


def _actions(ap) -> dict:
    return {s: a for a in ap._actions for s in a.option_strings}


def _help_blocks(ap) -> dict:
    """{flag: its --help entry, whitespace collapsed} of a parser's rendered help."""
    text = ap.format_help()
    blocks, cur = {}, None
    for line in text.splitlines():
        m = re.match(r"^  (-{1,2}[\w-]+)", line)
        if m:
            cur = m.group(1)
            blocks[cur] = line.strip()
        elif cur is not None and line.startswith("    "):
            blocks[cur] += " " + line.strip()
        else:
            cur = None
    return {k: " ".join(v.split()) for k, v in blocks.items()}


#: the shared flags and the commands each must appear in
SHARED = {
    "--delay-rate": ("synth", "certify"),
    "--mismatch": ("synth", "certify"),
    "--controller-rho": ("synth", "certify", "simulate"),
    "--exchange-period": ("simulate", "sim.closedloop"),
    "--transport-delay": ("simulate", "sim.closedloop"),
    "--transport": ("simulate", "sim.closedloop"),
    "--packet-loss": ("simulate", "sim.closedloop"),
    "--max-losses": ("simulate", "sim.closedloop"),
    "--jitter": ("simulate", "sim.closedloop"),
    "--exchange-seed": ("simulate", "sim.closedloop"),
    "--seed": ("simulate", "sim.closedloop"),
    "--rerun": ("simulate", "sim.closedloop"),
}
#: flags that several commands have with a meaning of their own (not one option)
OWN_MEANING = {"-h", "--help", "--out", "--agents", "--controller", "--solver", "--published", "--quiet", "--progress",
               "--plant"}


def _signature(a) -> tuple:
    return (tuple(a.option_strings), a.dest, a.default, a.help, a.metavar, a.choices, a.type, a.nargs)


def test_shared_flags_read_the_same_in_every_command(parsers):
    acts = {name: _actions(ap) for name, ap in parsers.items()}
    helps = {name: _help_blocks(ap) for name, ap in parsers.items()}
    for flag, where in SHARED.items():
        for name in where:
            assert flag in acts[name], f"{name} lost the shared flag {flag}"
        first = where[0]
        for name in where[1:]:
            assert _signature(acts[name][flag]) == _signature(acts[first][flag]), (flag, first, name)
            head = acts[first][flag].option_strings[0]  # an alias's entry is its flag's
            assert helps[name][head] == helps[first][head], (flag, first, name)
    # and no flag is declared twice with different words: any flag two commands share is a shared one
    names = list(parsers)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for flag in set(acts[a]) & set(acts[b]) - OWN_MEANING:
                assert flag in SHARED, f"{flag} in {a} and {b} but not declared by one helper (lpvctrl.app.flags)"
                assert _signature(acts[a][flag]) == _signature(acts[b][flag]), (flag, a, b)


def test_the_help_comparison_can_fail():
    # two hand-written declarations of one flag with different defaults, as --exchange-period was
    p, q = argparse.ArgumentParser(), argparse.ArgumentParser()
    p.add_argument("--exchange-period", type=float, default=None, help="period")
    q.add_argument("--exchange-period", type=float, default=0.05, help="period")
    assert _signature(_actions(p)["--exchange-period"]) != _signature(_actions(q)["--exchange-period"])
    assert _help_blocks(p)["--exchange-period"] == "--exchange-period EXCHANGE_PERIOD period"


def test_the_help_of_the_commands_shows_the_shared_text(monkeypatch, capsys):
    """The rendered --help (the text a person reads) of lpvctrl simulate and sim.closedloop, through
    their main() in process at a fixed width (tests/test_entry_points.py starts each command's
    --help as a process)."""
    from lpvctrl.app import cli
    from sim import closedloop

    monkeypatch.setenv("COLUMNS", "100")  # argparse reads the width when it renders

    def block(main, argv, flag):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        return _help_blocks(SimpleNamespace(format_help=lambda: out))[flag]

    for flag in ("--exchange-period", "--packet-loss", "--seed"):
        assert block(cli.main, ["simulate"], flag) == block(closedloop.main, [], flag)


# ----------------------------------------------------------------------------- DelayRate
@pytest.mark.parametrize("text, kind, bound", [("grad", "grad", None), ("any", "any", None), ("0.3", "bounded", 0.3),
                                               (0.3, "bounded", 0.3), (0, "bounded", 0.0)])
def test_delay_rate_parses_its_string_forms(text, kind, bound):
    d = DelayRate.parse(text)
    assert (d.kind, d.bound) == (kind, bound)
    assert DelayRate.parse(d) is d
    back = DelayRate.from_json(json.loads(json.dumps(d.to_json())))
    assert back == d and hash(back) == hash(d)
    assert d == text if not isinstance(text, str) or kind != "bounded" else d == float(text)


@pytest.mark.parametrize("bad", ["fast", 1.0, -0.1, True, None, "nan", "inf", [0.1]])
def test_delay_rate_refusals_name_the_field_and_the_value(bad):
    with pytest.raises(ValueError, match=r"design\.delay_rate: expected 'grad', 'any' or a bound") as e:
        DelayRate.parse(bad, "design.delay_rate")
    assert repr(bad) in str(e.value)
    assert e.value.for_flags().startswith("--design.delay-rate: expected")


def test_delay_rate_tau_dot_and_its_bound_on_a_box():
    delay = SimpleNamespace(grad=[0.5, -0.25])
    box = SimpleNamespace(names=("a", "b"), s=2, rate=[2.0, 4.0])
    rd = [1.5, -3.0]
    assert GRAD.tau_dot(delay, box)(rd) == pytest.approx(0.5 * 1.5 + 0.25 * 3.0)
    assert GRAD.tau_dot_max(delay, box) == pytest.approx(0.5 * 2.0 + 0.25 * 4.0)  # sum |grad_j| rate_j
    assert DelayRate.parse(0.2).tau_dot(delay, box)(rd) == 0.2 and DelayRate.parse(0.2).tau_dot_max(delay, box) == 0.2
    assert ANY.tau_dot_max(delay, box) is None and not ANY.uses_Q and GRAD.uses_Q
    # grad with an unbounded rate on a parameter tau depends on: tau_dot is unbounded
    with pytest.raises(ValueError, match=r"delay\.grad: tau depends on \['b'\], whose rate bound is inf"):
        GRAD.tau_dot(delay, SimpleNamespace(names=("a", "b"), s=2, rate=[2.0, math.inf]))
    assert ANY.tau_dot(delay, SimpleNamespace(names=("a", "b"), s=2, rate=[2.0, math.inf]))(rd) == 0.0


def test_delay_rate_words():
    assert [str(GRAD), str(ANY), str(DelayRate.parse(0.25))] == ["grad", "any", "0.25"]
    assert [GRAD.describe(), ANY.describe(), DelayRate.parse(0.25).describe()] == [
        "grad tau . rho_dot", "any (Q = 0)", "|tau_dot| <= 0.25"]
    assert f"{DelayRate.parse(0.25)!r}" == "0.25" and f"{ANY!r}" == "'any'"  # messages quote it as the old string


# ----------------------------------------------------------------------------- the choices
@pytest.mark.parametrize("cls, values, field", [
    (Mode, ("vertex", "grid"), "mode"), (Region, ("grid", "box"), "region"),
    (Form, ("reduced", "reduced-only", "schur"), "form"), (Functional, ("jensen", "wirtinger"), "functional"),
    (Multiplier, ("full", "scalar"), "multiplier"), (ControllerRho, ("own", "common"), "controller_rho"),
    (CertificateKind, ("full", "fast", "claim"), "certificate")])
def test_choices_parse_and_refuse_naming_the_field(cls, values, field):
    assert tuple(str(m) for m in cls) == values
    for v in values:
        m = cls.parse(v)
        assert m == v and json.dumps(m) == json.dumps(v) and repr(m) == repr(v) and cls.parse(m) is m
    with pytest.raises(ValueError) as e:
        cls.parse("nope")
    alts = ", ".join(repr(v) for v in values[:-1]) + f" or {values[-1]!r}"
    assert str(e.value) == f"{field}: expected {alts}, got 'nope'"
    assert e.value.for_flags() == f"--{field.replace('_', '-')}: expected {alts}, got 'nope'"


def test_mismatch_parsing():
    assert parse_mismatch("0.5,0") == (0.5, 0.0) and parse_mismatch([0.1]) == (0.1,) and parse_mismatch(0.2) == (0.2,)
    assert parse_mismatch(None) is None
    for bad in ("a,b", "-1", [math.nan], [True], "", []):
        with pytest.raises(ValueError, match="mismatch: expected"):
            parse_mismatch(bad)
    with pytest.raises(ValueError, match=r"mismatch: expected 2 finite bounds >= 0 \(one per parameter \['a', 'b'\]\)"):
        parse_mismatch("0.1", "mismatch", 2, ("a", "b"))


# ----------------------------------------------------------------------------- AnalysisOptions
def test_analysis_options_parse_and_round_trip():
    a = AnalysisOptions(delay_rate="0.3", mismatch=[0.5, 0], controller_rho="common", region="grid",
                        multiplier="scalar")
    assert a.delay_rate == DelayRate.parse(0.3) and a.mismatch == (0.5, 0.0) and a.region is Region.GRID
    d = json.loads(json.dumps(a.to_json()))
    assert d == {"delay_rate": 0.3, "mismatch": [0.5, 0.0], "controller_rho": "common", "region": "grid",
                 "multiplier": "scalar", "functional": "jensen", "form": "reduced"}
    assert AnalysisOptions.from_json(d) == a
    with pytest.raises(ValueError, match=r"analysis options: unknown keys \['gama'\]"):
        AnalysisOptions.from_json(dict(d, gama=1))
    # the Wirtinger functional has no reduced form
    assert AnalysisOptions(functional="wirtinger").form is Form.SCHUR


@pytest.mark.parametrize("kw, msg, flags", [
    (dict(functional="wirtinger", delay_rate="any"), "functional='wirtinger': needs delay_rate 'grad'",
     "--functional wirtinger: needs --delay-rate grad and no --mismatch, got --delay-rate any"),
    (dict(functional="wirtinger", delay_rate=0.3), r"functional='wirtinger': needs delay_rate 'grad'.*got 0.3",
     "--functional wirtinger: needs --delay-rate grad"),
    (dict(functional="wirtinger", mismatch=[0.1, 0]), "functional='wirtinger': mismatch channels are not supported",
     "--functional wirtinger: needs --delay-rate grad and no --mismatch, got --mismatch 0.1,0.0"),
    (dict(region="everywhere"), "region: expected 'grid' or 'box', got 'everywhere'", "--region: expected"),
    (dict(delay_rate=2), "delay_rate: expected 'grad', 'any' or a bound", "--delay-rate: expected"),
])
def test_analysis_rules_are_refused_at_construction(kw, msg, flags):
    with pytest.raises(OptionError, match=msg) as e:
        AnalysisOptions(**kw)
    assert e.value.for_flags().startswith(flags)


def test_a_zero_mismatch_is_no_mismatch_for_the_wirtinger_rule():
    assert not AnalysisOptions(functional="wirtinger", mismatch=[0.0, 0.0]).has_mismatch


def test_analysis_plant_rules():
    plant = SimpleNamespace(s=2, params=("rho1", "rho2"), delay=SimpleNamespace(grad=[0.0, 1.0]),
                            box=SimpleNamespace(names=("rho1", "rho2"), s=2, rate=[1.0, math.inf]))
    with pytest.raises(ValueError, match=r"mismatch: expected 2 finite bounds"):
        AnalysisOptions(mismatch=[0.1], delay_rate="any").check_plant(plant)
    with pytest.raises(ValueError, match=r"delay\.grad: tau depends on \['rho2'\]"):
        AnalysisOptions().check_plant(plant)
    assert AnalysisOptions(delay_rate="any").check_plant(plant).delay_rate is ANY


# ----------------------------------------------------------------------------- SynthesisOptions
def test_synthesis_options_defaults_are_synthesize_defaults():
    """The constructor's defaults are lpvctrl.synthesize's (the cache fills its key from those)."""
    import inspect

    from lpvctrl.synth.pipeline import synthesize

    sig = inspect.signature(synthesize).parameters
    for name, value in SynthesisOptions().keywords().items():
        assert json_value(value) == json_value(sig[name].default), name


def test_synthesis_options_round_trip():
    o = SynthesisOptions(mode="grid", grid=5, delay_rate="any", mismatch="0.1,0", controller_rho="common",
                         hold=0.01, hold_iter=2)
    d = json.loads(json.dumps(o.to_json()))
    assert d["delay_rate"] == "any" and d["mode"] == "grid" and d["mismatch"] == [0.1, 0.0]
    assert SynthesisOptions.from_json(d) == o


@pytest.mark.parametrize("kw, msg", [
    (dict(grid=5), r"grid: only used with mode 'grid', got grid 5 with mode 'vertex'"),
    (dict(mode="grid", grid=1), r"grid: expected an integer >= 2 points per axis, got 1"),
    (dict(mode="grid", grid=2.5), r"grid: expected an integer >= 2"),
    (dict(mode="corner"), r"mode: expected 'vertex' or 'grid', got 'corner'"),
    (dict(certificate="quick"), r"certificate: expected 'full', 'fast' or 'claim', got 'quick'"),
    (dict(certificate="fast", delay_rate="any"), r"certificate 'fast': needs delay_rate 'grad'"),
    (dict(certificate="claim", mismatch=[0.1]), r"certificate 'claim': needs no mismatch"),
    (dict(certificate="fast", certify_region="grid"), r"certificate 'fast': needs certify_region 'box'"),
    (dict(certify_region="all"), r"certify_region: expected 'grid' or 'box', got 'all'"),
    (dict(hold=-1.0, delay_rate="any"), r"hold: expected a control period > 0"),
    (dict(hold=math.nan, delay_rate="any"), r"hold: expected a control period > 0"),
    (dict(hold=0.01), r"hold: .*needs delay_rate 'any', got 'grad'"),
    (dict(hold=0.01, delay_rate="any", mismatch=[0.1]), r"hold with mismatch: .*controller_rho 'common'"),
    (dict(hold=0.01, delay_rate="any", certify_result=False), r"hold: .*certify_result=False"),
    (dict(hold=0.01, delay_rate="any", controller_rho="common", mismatch=[0.1], hold_mismatch=[0.1]),
     r"hold_mismatch: expected either mismatch .* or hold_mismatch"),
    (dict(hold_mismatch=[0.1]), r"hold_mismatch: only with hold"),
    (dict(hold=0.01, delay_rate="any", hold_iter=-1), r"hold_iter: expected a number of V-K rounds >= 0"),
    (dict(mismatch="x"), r"mismatch: expected"),
])
def test_synthesis_rules_are_refused_at_construction(kw, msg):
    with pytest.raises(OptionError, match=msg):
        SynthesisOptions(**kw)


def test_the_fast_certificate_without_certify_result_is_not_refused():
    """The fast routes' rules are about their certificate: without one there is nothing to cover."""
    assert not SynthesisOptions(certificate="fast", delay_rate="any", certify_result=False).needs_vertex_exact_plant
    assert SynthesisOptions(certificate="claim").needs_vertex_exact_plant


def test_synthesize_refuses_before_building_a_problem(monkeypatch):
    """lpvctrl.synthesize parses its keywords once into SynthesisOptions: a refused combination
    builds nothing (and the string forms stay accepted at the door)."""
    import lpvctrl
    import lpvctrl.synth.pipeline as pipeline

    monkeypatch.setattr(pipeline, "build_synthesis", lambda *a, **k: pytest.fail("built a problem"))
    p = lpvctrl.load_plant("unicycle")
    with pytest.raises(ValueError, match=r"mismatch: expected 2 finite bounds"):
        lpvctrl.synthesize(p, mismatch=[0.1])
    with pytest.raises(ValueError, match=r"certificate 'fast': needs delay_rate 'grad'"):
        lpvctrl.synthesize(p, delay_rate="any", certificate="fast")


# ----------------------------------------------------------------------------- provenance
def test_controller_provenance_is_typed_and_reads_old_files():
    import dataclasses
    import glob

    import lpvctrl

    pub = lpvctrl.published_controller("unicycle")
    assert pub.provenance.delay_rate is GRAD and pub.provenance.mode is Mode.VERTEX  # no options recorded
    c = dataclasses.replace(pub, info=dict(pub.info, delay_rate=0.4, mode="grid", grid=5, controller_rho="common",
                                           gamma_claimed=0.3, certificate_kind="fast"))
    p = c.provenance
    assert (p.delay_rate, p.mode, p.grid, p.controller_rho, p.gamma_claimed, p.certificate_kind) == (
        DelayRate.parse(0.4), Mode.GRID, 5, ControllerRho.COMMON, 0.3, CertificateKind.FAST)
    for key, bad in (("delay_rate", "sometimes"), ("mode", "corner"), ("gamma_claimed", "big"), ("grid", 2.5)):
        with pytest.raises(ValueError, match=rf"info\.{key}: "):
            dataclasses.replace(pub, info=dict(pub.info, **{key: bad})).provenance
    files = sorted(glob.glob("renders/controllers_vk/*.json"))
    assert files, "the committed controller files"
    for f in files:  # files written before the types: the same format, read typed
        prov = lpvctrl.load_controller(f).provenance
        assert prov.delay_rate is GRAD or isinstance(prov.delay_rate, DelayRate)


def test_typed_options_write_the_old_json():
    """A controller whose info holds typed options writes the plain strings (the on-disk format)."""
    import dataclasses

    import lpvctrl

    pub = lpvctrl.published_controller("unicycle")
    c = dataclasses.replace(pub, info=dict(pub.info, delay_rate=ANY, controller_rho=ControllerRho.COMMON))
    d = c.to_dict()
    assert d["info"]["delay_rate"] == "any" and type(d["info"]["controller_rho"]) is str
    assert lpvctrl.Controller.from_dict(json.loads(json.dumps(d))).provenance.delay_rate is ANY


# ----------------------------------------------------------------------------- the exchange flags
def _exchange(parser, argv, default_period):
    from lpvctrl.app.flags import exchange_from_args

    return exchange_from_args(parser.parse_args(argv), default_period)


def test_one_exchange_declaration_gives_one_exchange(parsers):
    sim_args = ["unicycle"]
    net_args = ["vtol", "--out", "x.npz"]
    flags = ["--exchange-period", "0.1", "--transport", "0.02", "--packet-loss", "0.3", "--max-losses", "2",
             "--jitter", "0.01", "--seed", "4"]
    a = _exchange(parsers["simulate"], net_args + flags, None)
    b = _exchange(parsers["sim.closedloop"], sim_args + flags, 0.05)
    assert a == b and (a.period, a.transport, a.packet_loss, a.max_losses, a.jitter, a.seed) == (
        0.1, 0.02, 0.3, 2, 0.01, 4)
    assert _exchange(parsers["simulate"], net_args + ["--exchange-seed", "9", "--exchange-period", "0.1"],
                     None).seed == 9
    # the engines' defaults: the network simulator's continuous link, the physics' 0.05 s rounds
    assert _exchange(parsers["simulate"], net_args, None) is None
    assert _exchange(parsers["sim.closedloop"], sim_args, 0.05).period == 0.05
    assert _exchange(parsers["sim.closedloop"], sim_args + ["--exchange-period", "continuous"], 0.05) is None


@pytest.mark.parametrize("argv, msg", [
    (["--exchange-period", "0"], "--exchange-period: expected a positive number of seconds or 'continuous'"),
    (["--exchange-period", "nan"], "--exchange-period: expected"),
    (["--exchange-period", "continuous", "--jitter", "0.1"], "--jitter: need a sampled exchange"),
    (["--packet-loss", "0.2"], "--max-losses: --packet-loss 0.2 needs --max-losses K"),
    (["--packet-loss", "1.5", "--max-losses", "1"], r"--packet-loss: expected a number in \[0, 1\], given 1.5"),
    (["--jitter", "-1"], "--jitter: expected a non-negative finite number, given -1"),
    (["--max-losses", "-1"], "--max-losses: expected a non-negative integer, given -1"),
])
def test_exchange_refusals_name_the_flag(parsers, argv, msg):
    with pytest.raises(ValueError, match=msg):
        _exchange(parsers["sim.closedloop"], ["unicycle", *argv], 0.05)


def test_check_outputs(tmp_path):
    from lpvctrl.app.flags import check_outputs

    ns = SimpleNamespace(out=str(tmp_path / "a.npz"), rerun=str(tmp_path / "a.npz"), sheet=None)
    with pytest.raises(ValueError, match=r"--rerun: expected a \.rrd file name"):
        check_outputs(ns, {"out": ".npz", "rerun": ".rrd"})
    with pytest.raises(ValueError, match=r"--rerun: expected a file other than --out"):
        check_outputs(ns, {"out": ".npz", "rerun": ".npz"})
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match=r"--out: .*is a file, not a directory"):
        check_outputs(SimpleNamespace(out=str(tmp_path / "f" / "x.npz")), {"out": ".npz"})
    check_outputs(SimpleNamespace(out=str(tmp_path / "new" / "x.npz"), sheet=None), {"out": ".npz", "sheet": ".png"})
    assert not (tmp_path / "new").exists()  # checked, nothing created


def test_provenance_round_trips_through_a_controller_file(tmp_path):
    """What a synthesis records (Provenance.to_info) is what a file gives back (from_info), typed."""
    import dataclasses

    import lpvctrl
    from lpvctrl.model.controller import Provenance

    prov = Provenance(source="synthesis", mode="grid", grid=4, delay_rate=0.2, mismatch=[0.1, 0.0],
                      controller_rho="common", certificate_kind="full", gamma_star=0.25, gamma_claimed=0.26,
                      conditioning={"enabled": True})
    assert prov.mode is Mode.GRID and prov.delay_rate == DelayRate.parse(0.2)
    pub = lpvctrl.published_controller("unicycle")
    f = dataclasses.replace(pub, info=prov.to_info()).save(tmp_path / "c.json")
    back = lpvctrl.load_controller(f).provenance
    assert back == dataclasses.replace(prov, conditioning={"enabled": True})
    assert json.loads(f.read_text())["info"]["delay_rate"] == 0.2  # the on-disk form: the plain number


def test_a_typed_option_keys_the_cache_as_its_string():
    """The synthesis cache keys an option by its JSON form: the string and the type are one problem
    (solved once), another value is another key."""
    from lpvctrl.synth.cache import cache_key

    k = cache_key("unicycle", {"delay_rate": "any", "mode": "vertex", "controller_rho": "own"})
    assert k == cache_key("unicycle", {"delay_rate": ANY, "mode": Mode.VERTEX, "controller_rho": ControllerRho.OWN})
    assert k != cache_key("unicycle", {"delay_rate": GRAD})
    assert cache_key("unicycle", {"delay_rate": 0.3}) == cache_key("unicycle", {"delay_rate": DelayRate.parse("0.3")})
