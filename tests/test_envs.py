"""The consensus task as PettingZoo / Gymnasium environments (sim.envs, issue 21): the libraries'
own API checkers, the certified policy against `python -m sim.closedloop` (the same run, in
process), the observation, reward and seeding definitions, the evaluation command and the docs'
example."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import lpvctrl

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

import gymnasium  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test  # noqa: E402

import sim.envs  # noqa: E402
from sim import closedloop  # noqa: E402
from sim.envs import consensus_v0, evaluate  # noqa: E402
from sim.exchange import default_exchange  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

#: the checkers' advice on unbounded / unnormalised Box spaces: the physics' quantities are unbounded
#: and the commands are in the robot's units, by design (docs/environments.md)
ADVICE = ("minimum value is -infinity", "maximum value is infinity", "recommend using a symmetric and normalized",
          "minimum action space value is -infinity", "maximum action space value is infinity")


def _no_warnings_but_advice(caught):
    other = [str(w.message) for w in caught if not any(a in str(w.message) for a in ADVICE)]
    assert other == []


@pytest.fixture(scope="session")
def uni():
    """(controller, plant): the unicycle's physical controller, certified (held loop, whole box, any
    delay rate): the shipped one re-checked without a solver (lpvctrl.synth.shipped; the session's
    cache is empty). Synthesised here without the hold it cost 14 s of the suite."""
    from sim.closedloop import physical_controller

    return physical_controller("unicycle")


def _run(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    steps = []
    while env.agents:
        act = policy(obs)
        obs, rew, term, trunc, info = env.step(act)
        steps.append((act, obs, rew, info))
    return steps


def test_import_is_light_and_registration_works_in_any_order():
    # nothing heavy at import; imported before gymnasium, sim.envs cannot register, and the id's
    # module syntax (gymnasium.make("sim.envs.registration:lpvctrl/Consensus-v0")) imports the
    # module that does
    code = ("import sys, sim.envs, sim.envs.consensus_v0, sim.envs.evaluate; "
            "print(sorted(m for m in ('mujoco', 'gymnasium', 'pettingzoo', 'matplotlib', 'cvxpy') if m in sys.modules)); "
            "import gymnasium, importlib; print(sim.envs.ENV_ID in gymnasium.registry); "
            "importlib.import_module('sim.envs.registration'); print(gymnasium.spec(sim.envs.ENV_ID).entry_point)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split("\n")[:3] == ["[]", "False", "sim.envs.consensus_v0:gym_env"]


def test_evaluate_help():
    out = subprocess.run([sys.executable, "-m", "sim.envs.evaluate", "--help"], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    assert "usage: python -m sim.envs.evaluate" in out.stdout and "MODULE:FACTORY" in out.stdout


@pytest.mark.parametrize("robot", ["unicycle", "vtol", "diffdrive"])
def test_pettingzoo_parallel_api(robot, uni):
    # unicycle: a controller certified for its physical plant (see `uni`); vtol and diffdrive: the
    # published gains (their physical controllers' held-loop certificates take minutes)
    ctrl = {"unicycle": uni[0], "vtol": "published", "diffdrive": "published"}[robot]
    env = consensus_v0.parallel_env(robot, 3, seconds=0.08, controller=ctrl)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning of the checker is a failure
        parallel_api_test(env, num_cycles=20)
    assert env.agents == []  # truncated at the step limit, every agent
    assert env.max_steps == 8


def test_pettingzoo_aec_api_and_seed_test(uni):
    ctrl, _ = uni
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(consensus_v0.env("unicycle", 3, seconds=0.05, controller=ctrl), num_cycles=10)
    _no_warnings_but_advice(caught)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: consensus_v0.parallel_env("unicycle", 3, seconds=0.05, controller=ctrl),
                           num_cycles=5)


def test_gymnasium_make_and_check_env(uni, tmp_path):
    assert sim.envs.ENV_ID in gymnasium.registry  # registered when sim.envs met an imported gymnasium
    cfile = str(uni[0].save(tmp_path / "c.json"))  # make's keywords are copied: a file name, not the object
    env = gymnasium.make("lpvctrl/Consensus-v0", robot="unicycle", n_agents=3, seconds=0.1, controller=cfile)
    p = env.unwrapped.parallel
    per_agent = sum(gymnasium.spaces.flatdim(p.observation_space(a)) for a in p.possible_agents)
    assert env.observation_space.shape == (per_agent,)
    assert env.action_space.shape == (3 * (2 + p.message_dim),)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    _no_warnings_but_advice(caught)
    env.close()


def test_certified_policy_is_the_closedloop_run(uni, tmp_path, capsys):
    """N = 5 unicycles through the push at 4 s: consensus down > 10x, inside the envelope, and
    the same run as `python -m sim.closedloop unicycle --agents 5 --seconds 5 --seed 3`."""
    ctrl, plant = uni
    env = consensus_v0.parallel_env("unicycle", 5, seconds=5.0, controller=ctrl)
    steps = _run(env, consensus_v0.certified_policy(env), seed=3)
    assert len(steps) == 500
    traj = env.trajectory()
    e = traj.consensus_error()
    assert e[0] / e[-1] >= 10.0
    assert traj.envelope["inside"] and traj.envelope["fraction_inside"] == 1.0
    assert all(info["envelope_inside"] for _, _, _, infos in steps for info in infos.values())
    assert steps[-1][3]["agent_0"]["gamma_certified"] == pytest.approx(ctrl.gamma)
    assert steps[-1][3]["agent_0"]["coverage"]["region"] == "whole box"
    # the command line, in process, with the same seed and the same controller (its file)
    out = tmp_path / "C.json"
    cfile = ctrl.save(tmp_path / "c.json")
    assert closedloop.main(["unicycle", "--controller", str(cfile), "--agents", "5", "--seconds", "5", "--seed", "3",
                            "--out", str(out)]) == 0
    capsys.readouterr()
    cli = json.loads(out.read_text())
    mine = closedloop.consensus_summary(traj, after=4.0)
    for k in ("initial", "final", "peak_after_disturbance", "final_disagreement", "switches"):
        assert mine[k] == pytest.approx(cli[k], rel=1e-9, abs=1e-14), k
    np.testing.assert_allclose(mine["series"]["consensus_error"], cli["series"]["consensus_error"],
                               rtol=1e-9, atol=1e-14)
    assert cli["envelope"]["inside"] and cli["envelope"]["fraction_inside"] == 1.0
    # and array by array against the loop it runs (every state, every input applied)
    ref = closedloop.run_scenario("unicycle", ctrl, 5, 5.0, rng=3, plant=plant)
    np.testing.assert_allclose(traj.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.u[:-1], ref.u[:-1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(traj.sigma, ref.sigma)


@pytest.mark.parametrize("robot, scenario", [("vtol", {"gust_start": 0.05, "gust_end": 0.3}), ("diffdrive", {})])
def test_certified_policy_is_the_loops_run_on_the_other_robots(robot, scenario):
    """The VTOL (ny = 1 < n = 4: the policy sees only its vertical speed; its gust moved to the
    start) and the wheeled diffdrive, with the published gains: the env's run is the closed
    loop's, state by state."""
    env = consensus_v0.parallel_env(robot, 3, seconds=0.4, controller="published", scenario=scenario)
    _run(env, consensus_v0.certified_policy(env), seed=1)
    traj = env.trajectory()
    # the env's default exchange is python -m sim.closedloop's (a round every 50 ms) for any controller
    ref = closedloop.run_scenario(robot, env.controller, 3, 0.4, rng=1, plant=env.plant,
                                  exchange=default_exchange(1), **scenario)
    assert np.ptp(ref.x) > 0  # something moves
    np.testing.assert_allclose(traj.x, ref.x, rtol=0, atol=1e-10 * max(1.0, np.abs(ref.x).max()))
    np.testing.assert_allclose(traj.u[:-1], ref.u[:-1], rtol=0, atol=1e-10 * max(1.0, np.abs(ref.u).max()))


def test_lossy_jittery_exchange_is_the_closedloop_one(uni):
    """Packet loss and jitter reach the env's exchange as they reach sim.closedloop's."""
    ctrl, plant = uni
    kw = dict(exchange_period=0.05, packet_loss=0.3, max_losses=1, jitter=0.02)
    env = consensus_v0.parallel_env("unicycle", 4, seconds=1.5, controller=ctrl, **kw)
    _run(env, consensus_v0.certified_policy(env), seed=5)
    traj = env.trajectory()
    prof = closedloop.exchange_from_args(closedloop_args(seed=5, **kw), None)[0]
    ref = closedloop.run_scenario("unicycle", ctrl, 4, 1.5, rng=5, plant=plant, exchange=prof)
    assert traj.exchange["rounds_lost"] == ref.exchange["rounds_lost"] > 0
    np.testing.assert_allclose(traj.age, ref.age, atol=1e-12)
    np.testing.assert_allclose(traj.x, ref.x, rtol=0, atol=1e-12)


def closedloop_args(seed, exchange_period, packet_loss, max_losses, jitter):
    import argparse

    return argparse.Namespace(push=None, gust=None, exchange_period=exchange_period, transport_delay=None,
                              packet_loss=packet_loss, max_losses=max_losses, jitter=jitter, seed=seed,
                              exchange_seed=None)


def test_observation_reward_and_info_definitions(uni):
    ctrl, _ = uni
    w = 0.05
    # a round every tick, 30 ms transport: the round in use at tick s is the one sent at s - 3
    env = consensus_v0.parallel_env("unicycle", 5, seconds=0.3, controller=ctrl, effort_weight=w,
                                    exchange_period=0.01, transport=0.03)
    rng = np.random.default_rng(0)

    def noisy(obs):  # commands and messages a learner might send: arbitrary
        return {a: env.action(rng.normal(0, 0.3, 2), rng.normal(0, 1, env.message_dim)) for a in obs}

    steps = _run(env, noisy, seed=2)
    traj = env.trajectory()
    for s, (act, obs, rew, info) in enumerate(steps, start=1):
        P = traj.patterns[traj.sigma[s]]
        for a, o in obs.items():
            i = int(a.split("_")[1])
            x_i, u_i = traj.x[s, i], env.split_action(act[a])[0]
            # reward: -(|x_i|^2 + w |u_i|^2), x_i at the new tick, u_i the command it applied
            assert rew[a] == pytest.approx(-(x_i @ x_i + w * u_i @ u_i), rel=1e-12)
            assert info[a]["consensus_error"] == pytest.approx(np.linalg.norm(x_i), rel=1e-12)
            np.testing.assert_array_equal(o["y"], traj.x[s, i])  # the unicycle measures its state
            cols = np.flatnonzero(P[i])
            k = cols.size
            assert o["mask"].tolist() == [1] * k + [0] * (env.slots - k)
            np.testing.assert_array_equal(o["weights"][:k], P[i, cols])
            assert o["time"][0] == pytest.approx(traj.t[s])
        assert info["agent_0"]["team_consensus_error"] == pytest.approx(traj.consensus_error()[s], rel=1e-12)
    # the message agent j sent at tick q (its action at step q - 1) is in use at tick q + 3
    for s in (3, 10, len(steps)):
        obs = steps[s - 1][1]
        for i in range(5):
            o = obs[f"agent_{i}"]
            cols = np.flatnonzero(traj.patterns[traj.sigma[s]][i])
            sent = [np.zeros(env.message_dim) if s == 3 else env.split_action(steps[s - 4][0][f"agent_{j}"])[1]
                    for j in cols]
            np.testing.assert_array_equal(o["messages"][:cols.size], np.stack(sent))
            assert not o["messages"][cols.size:].any()
            assert o["message_age"][0] == pytest.approx(0.03)


def test_same_seed_same_run_other_seed_other_run(uni):
    ctrl, _ = uni
    env = consensus_v0.parallel_env("unicycle", 3, seconds=0.2, controller=ctrl)
    zero = consensus_v0.zero_policy(env)
    a = _run(env, zero, seed=11)
    x_a = env.trajectory().x
    b = _run(env, zero, seed=11)  # the same env, a second episode: nothing carried over
    np.testing.assert_array_equal(env.trajectory().x, x_a)
    assert [r for _, _, r, _ in a] == [r for _, _, r, _ in b]
    _run(env, zero, seed=12)
    assert not np.allclose(env.trajectory().x, x_a)


def test_gymnasium_certified_policy_is_the_parallel_one(uni):
    ctrl, _ = uni
    g = consensus_v0.gym_env("unicycle", 3, seconds=0.3, controller=ctrl)
    pol = consensus_v0.certified_policy(g)
    obs, _ = g.reset(seed=4)
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, info = g.step(pol(obs))
        total += r
        done = term or trunc
    x_flat = g.trajectory().x
    p = consensus_v0.parallel_env("unicycle", 3, seconds=0.3, controller=ctrl)
    steps = _run(p, consensus_v0.certified_policy(p), seed=4)
    np.testing.assert_array_equal(p.trajectory().x, x_flat)
    assert total == pytest.approx(sum(sum(rew.values()) for _, _, rew, _ in steps), rel=1e-12)


def test_bad_input_is_one_clear_error(uni):
    ctrl, _ = uni
    with pytest.raises(ValueError, match="n_agents: expected at least 2"):
        consensus_v0.parallel_env("unicycle", 1, controller=ctrl)
    with pytest.raises(ValueError, match="robot: expected one of"):
        consensus_v0.parallel_env("tank", 3)
    with pytest.raises(ValueError, match="render_mode: expected None or 'rgb_array'"):
        consensus_v0.parallel_env("unicycle", 3, controller=ctrl, render_mode="human")
    with pytest.raises(ValueError, match="max_losses: expected a bound"):
        consensus_v0.parallel_env("unicycle", 3, controller=ctrl, packet_loss=0.2)
    with pytest.raises(ValueError, match="controller: designed for plant 'vtol'"):
        import lpvctrl

        consensus_v0.parallel_env("unicycle", 3, controller=lpvctrl.published_controller("vtol"))
    env = consensus_v0.parallel_env("unicycle", 3, seconds=0.1, controller=ctrl)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    obs, _ = env.reset(seed=0)
    act = consensus_v0.zero_policy(env)(obs)
    with pytest.raises(ValueError, match="'agent_2' has none"):
        env.step({a: v for a, v in act.items() if a != "agent_2"})
    act["agent_1"] = env.action([np.nan, 0.0])
    with pytest.raises(ValueError, match="expected finite commands"):
        env.step(act)
    act["agent_1"] = np.zeros(3)
    width = 2 + env.message_dim  # the command (v, omega), then the message (the controller's state)
    with pytest.raises(ValueError, match=rf"actions\['agent_1'\]: expected an array of shape \({width},\)"):
        env.step(act)
    with pytest.raises(ValueError, match=r"action: expected a command of shape \(2,\)"):
        env.action([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="environment: expected a sim.envs.consensus_v0 env"):
        consensus_v0.certified_policy(object())


@pytest.mark.gl
def test_render_rgb_array(uni):
    ctrl, _ = uni
    env = consensus_v0.parallel_env("unicycle", 3, seconds=0.05, controller=ctrl, render_mode="rgb_array",
                                    render_size=(160, 120))
    obs, _ = env.reset(seed=0)
    env.step(consensus_v0.certified_policy(env)(obs))
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # a scene, not a blank image


def _physical_is(monkeypatch, uni):
    """The robot's physical controller, where a command asks for it, is the session's (`uni`): the
    held design's certificate would take minutes here (see `uni`)."""
    monkeypatch.setattr(closedloop, "physical_controller", lambda robot, cache_dir=None, progress=False: uni)


def test_evaluate_command(uni, monkeypatch, tmp_path, capsys):
    _physical_is(monkeypatch, uni)
    out, js, fig = tmp_path / "t.csv", tmp_path / "r.json", tmp_path / "e.png"
    rc = evaluate.main(["unicycle", "--agents", "3", "--seconds", "3", "--seeds", "0", "1",
                        "--out", str(out), "--json", str(js), "--plot", str(fig)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| certified | 2 |" in text and "| zero | 2 |" in text and "| local_lqg | 2 |" in text
    assert "proportional" not in text  # not a default: it does next to nothing on a servo-driven plant
    lines = out.read_text().splitlines()
    assert lines[0].split(",") == list(evaluate.COLUMNS) and len(lines) == 1 + 3 * 2
    runs = {(r["policy"], r["seed"]): r for r in json.loads(js.read_text())}
    assert runs[("zero", 0)]["effort"] == 0.0
    # zero input: the slot runs away from the hand point, the certified controller closes the gap
    for s in (0, 1):
        assert runs[("certified", s)]["final_consensus_error"] < 0.1 * runs[("zero", s)]["final_consensus_error"]
        assert runs[("certified", s)]["initial_consensus_error"] == runs[("zero", s)]["initial_consensus_error"]
        # each agent's own LQG, ignoring the network: better than nothing, worse than the certified design
        assert runs[("certified", s)]["final_consensus_error"] < runs[("local_lqg", s)]["final_consensus_error"] \
            < 0.5 * runs[("zero", s)]["final_consensus_error"]
    assert fig.stat().st_size > 1000
    # bad input: one line, exit 2, nothing written
    bad = tmp_path / "bad.csv"
    assert evaluate.main(["unicycle", "--seconds", "1", "--policy", "nosuchmodule:f", "--out", str(bad)]) == 2
    assert "--policy: could not load 'nosuchmodule:f'" in capsys.readouterr().err and not bad.exists()
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["unicycle", "--agents", "1"])
    assert exc.value.code == 2
    assert evaluate.main(["unicycle", "--out", str(tmp_path / "t.txt")]) == 2
    assert "--out: expected a .csv file name" in capsys.readouterr().err


def test_docs_example_runs(uni, monkeypatch, capsys):
    """The ten-line example of docs/environments.md, as written there."""
    _physical_is(monkeypatch, uni)
    text = (ROOT / "docs" / "environments.md").read_text()
    m = re.search(r"<!-- example: evaluated by tests/test_envs.py -->\s*```python\n(.*?)```", text, re.S)
    assert m, "the example block is missing from docs/environments.md"
    code = m.group(1)
    assert len([ln for ln in code.splitlines() if ln.strip()]) <= 12
    exec(compile(code, "docs/environments.md", "exec"), {"__name__": "docs_example"})
    out = capsys.readouterr().out
    rows = {ln.split("|")[1].strip(): ln for ln in out.splitlines() if ln.startswith("| ") and "---" not in ln}
    assert {"mine", "certified"} <= set(rows)


@pytest.mark.parametrize("plant_name", ["unicycle", "vtol", "unicycle_physical", "vtol_physical", "diffdrive_physical"])
def test_local_lqg_stabilises_the_frozen_agent(plant_name):
    """The local LQG baseline on the agent's own plant held over the period: the closed loop's map,
    probed through the agent's act(), is stable, and its eigenvalues are the separation principle's,
    eig(Ad - Bd K) and eig(Ad - Ad M C) (a second computation from the gains alone)."""
    from sim.envs._consensus import _LocalLQGAgent, local_lqg

    plant = lpvctrl.load_plant(plant_name)
    g = local_lqg(plant, 0.01)
    n, nu = g["Bd"].shape
    agent = _LocalLQGAgent(g, nu, 0)

    def step(x, xh):  # one period of the plant and the agent (no w)
        agent.xh = xh.copy()
        u = agent.act({"y": g["C"] @ x, "time": np.array([1.0])})[:nu]
        return np.concatenate([g["Ad"] @ x + g["Bd"] @ u, agent.xh])

    Phi = np.stack([step(e[:n], e[n:]) for e in np.eye(2 * n)], axis=1)
    lam = np.sort_complex(np.linalg.eigvals(Phi))
    sep = np.sort_complex(np.concatenate([np.linalg.eigvals(g["Ad"] - g["Bd"] @ g["K"]),
                                          np.linalg.eigvals(g["Ad"] - g["Ad"] @ g["M"] @ g["C"])]))
    assert np.abs(lam).max() < 1.0
    np.testing.assert_allclose(lam, sep, atol=1e-8)
