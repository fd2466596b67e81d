"""The plot panel and the certificate/envelope text of the videos, on hand-made trajectories with
known answers (cursor column, envelope colours, the first exit and its bound), and the VTOL view's
displayed deviations (visual gain) against the recorded pose."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sim import panel as PN


def fake_traj(T=201, N=3, s=1, envelope=False):
    t = np.linspace(0.0, 4.0, T)
    rng = np.random.default_rng(0)
    x = np.exp(-t)[:, None, None] * rng.normal(size=(1, N, 4))
    rho = 0.5 + 0.01 * np.sin(t)[:, None, None] * np.arange(1, N + 1)[None, :, None] * np.ones((1, 1, s))
    tr = SimpleNamespace(t=t, x=x, rho=rho, sigma=(t > 2).astype(int),
                         patterns=np.stack([np.eye(N), np.eye(N)]), control_dt=t[1] - t[0])
    if envelope:
        inside = t < 3.0
        tr.envelope_series = {"inside": inside, "violations": {"rate rho": ~inside, "delay": np.zeros(T, bool)}}
        tr.envelope = {"inside": False, "fraction_inside": float(inside.mean()),
                       "certificate": {"gamma": 0.25, "coverage": {"box": [[0], [1]], "mismatch": [0.02]}}}
    return tr


def test_coverage_text_and_mismatch():
    assert PN.coverage_text(None) == "coverage not recorded"
    assert PN.coverage_text("box only") == "box only"
    txt = PN.coverage_text({"box": [0, 1], "delay_rate": "any", "mismatch": [0.02]})
    assert txt == "box [0, 1]; delay_rate any; mismatch [0.02]"
    assert np.allclose(PN._mismatch({"mismatch": 0.5}, 2), [0.5, 0.5])
    assert np.allclose(PN._mismatch({"delta_bar": [0.1, 0.2]}, 2), [0.1, 0.2])
    assert PN._mismatch({"mismatch": [0.0]}, 1) is None
    assert PN._mismatch({"box": [0, 1]}, 1) is None


def test_violation_names_forms():
    assert PN.violation_names({"violations": {"a": [False, True], "b": [[True, False], [False, False]]}}, 0) == ["b"]
    assert PN.violation_names({"violations": {"a": [False, True]}}, 1) == ["a"]
    assert PN.violation_names({"violations": [None, "rate", ["delay", "box"]]}, 2) == ["delay", "box"]
    assert PN.violation_names({"violations": [None, "rate"]}, 0) == []
    assert PN.violation_names(None, 0) == []
    # the physics monitor's layout: (T, q) booleans and the q bound names
    env = {"violations": np.array([[False, False], [True, False], [True, True]]), "names": ["age", "mismatch[rho]"]}
    assert [PN.violation_names(env, k) for k in range(3)] == [[], ["age"], ["age", "mismatch[rho]"]]


def test_certificate_view_without_envelope_says_not_monitored():
    cv = PN.certificate_view(fake_traj())
    assert not cv.monitored and cv.gamma is None
    assert cv.lines() == ["no certified gamma for this controller", "envelope not monitored"]


def test_certificate_view_with_envelope_names_first_exit():
    tr = fake_traj(envelope=True)
    cv = PN.certificate_view(tr)
    assert cv.gamma == 0.25 and cv.monitored and cv.stayed_inside is False
    k = int(np.flatnonzero(tr.t >= 3.0)[0])
    assert cv.first_exit == (float(tr.t[k]), ["rate rho"])
    lines = cv.lines()
    assert lines[0] == "certified gamma = 0.25, covers: box [[0], [1]]; mismatch [0.02]"
    assert lines[1] == f"run LEFT the envelope at t = {tr.t[k]:.2f} s (rate rho)"
    assert np.allclose(cv.delta, [0.02])
    tr.envelope_series["inside"] = np.ones(tr.t.size, bool)
    assert PN.certificate_view(tr).lines()[1] == "run stayed inside the certified envelope"
    tr.envelope_series["inside"] = np.ones(5, bool)
    with pytest.raises(ValueError, match="envelope_series.inside"):
        PN.certificate_view(tr)


def _red_columns(img, y0, y1):
    band = img[y0:y1].astype(int)
    red = (band[..., 0] == 200) & (band[..., 1] == 30) & (band[..., 2] == 30)
    return np.flatnonzero(red.sum(axis=0) > 0.9 * (y1 - y0))


def test_panel_cursor_moves_with_time_and_fades_the_future():
    tr = fake_traj()
    p = PN.Panel(tr, 300, 400, box=([0.0], [1.0]), params=["rho"])
    assert p.frame(0).shape == (400, 300, 3)
    for k in (20, 100, 180):
        img = p.frame(k)
        xc = p.cursor_x(float(tr.t[k]))
        cols = _red_columns(img, p.y_top + 2, p.y_bot - 2)
        assert set(cols) == {xc - 1, xc}
        # left of the cursor is the bright drawing, right of it the faded one
        assert np.array_equal(img[p.y_top:p.y_bot, p.x0_px.__int__() + 1:xc - 1],
                              p.bright[p.y_top:p.y_bot, p.x0_px.__int__() + 1:xc - 1])
        assert np.array_equal(img[p.y_top:, xc + 1:], p.faded[p.y_top:, xc + 1:])
    # the cursor spans the time axis: t = 0 at the left edge, t_end at the right
    assert abs(p.cursor_x(0.0) - p.x0_px) <= 0.5 and abs(p.cursor_x(4.0) - p.x1_px) <= 0.5
    assert p.bright.min() < 100  # something is drawn


def test_panel_status_colour_follows_the_envelope():
    tr = fake_traj(envelope=True)
    p = PN.Panel(tr, 300, 400, box=([0.0], [1.0]))
    k_in, k_out = 10, int(np.flatnonzero(tr.t >= 3.5)[0])
    box_in = p.frame(k_in)[4:10, 6:40].reshape(-1, 3).mean(axis=0)
    box_out = p.frame(k_out)[4:10, 6:40].reshape(-1, 3).mean(axis=0)
    assert box_in[1] > box_in[0] and box_out[0] > box_out[1]   # green, then red
    # the envelope strip (bottom axis) is green before t = 3 and red after
    y = p.y_bot - 3
    g, r = p.bright[y, p.cursor_x(1.0)], p.bright[y, p.cursor_x(3.8)]
    assert tuple(g) == PN.GREEN and tuple(r) == PN.RED


def test_panel_too_small_is_a_clear_error():
    with pytest.raises(ValueError, match="panel"):
        PN.Panel(fake_traj(), 100, 100)


def test_unicycle_view_refuses_a_visual_gain():
    from sim.robots import get

    with pytest.raises(ValueError, match="--visual-gain"):
        get("unicycle").render_view(None, None, 3.0)
    with pytest.raises(ValueError, match="--visual-gain"):
        get("vtol").render_view(None, None, -1.0)


def test_vtol_view_scales_deviations_from_the_trim_slots():
    import lpvctrl
    from sim.closedloop import run_scenario
    from sim.robots import get

    traj = run_scenario("vtol", lpvctrl.published_controller("vtol"), 2, 2.0)
    model = traj.scene.model
    K = 7.0
    v1, vK = get("vtol").render_view(model, traj, 1.0), get("vtol").render_view(model, traj, K)
    v1.setup()
    vK.setup()
    k = 150  # during the gust
    U0 = traj.events["U0_mps"]
    trim = U0 * traj.t[k]
    assert np.array_equal(v1.qpos(k), traj.qpos[k])
    q, qK = traj.qpos[k], vK.qpos(k)
    assert np.allclose(qK[vK.qx] - trim, K * (q[vK.qx] - trim))
    assert np.allclose(qK[vK.qz], K * q[vK.qz]) and np.allclose(qK[vK.qth], K * q[vK.qth])
    assert np.abs(q[vK.qth]).max() > 1e-4  # the gust pitched them: the check is not vacuous
    # displayed positions: the slot plus K times the deviation (edges: same sample)
    slot = traj.positions[0] + np.array([trim, 0.0, 0.0])
    assert np.allclose(vK.positions([k], k)[0], slot + K * (traj.positions[k] - slot), atol=1e-9)
    assert any("VISUAL GAIN x7" in n for n in vK.notes()) and not any("GAIN" in n for n in v1.notes())


def test_certificate_view_from_the_controller(vtol):
    tr = fake_traj()
    tr.events = {}
    ctrl = SimpleNamespace(gamma=0.30, info={"certificate": {"passed": True, "gamma_certified": 0.31}})
    cv = PN.certificate_view(tr, ctrl, vtol)
    assert cv.gamma == 0.31 and cv.certified
    assert cv.coverage == PN.plant_coverage(vtol)
    assert "rho in [0, 1], |rho'| <= 0.02" in cv.coverage and "any N" in cv.coverage
    # where the gamma comes from (issue 22 item 3): made in this process, not read from a file
    assert cv.lines()[0].startswith("certified gamma = 0.31 (certified in this run), covers: a common rho in [0, 1]")
    tr.events = {"certificate_covers": "the kinematic model only"}
    assert PN.certificate_view(tr, ctrl, vtol).coverage == "the kinematic model only"
    failed = SimpleNamespace(gamma=0.30, info={"certificate": {"passed": False, "gamma_certified": None}})
    cv = PN.certificate_view(tr, failed, vtol)
    assert not cv.certified and cv.lines()[0].startswith("claimed gamma = 0.3, NOT certified")
