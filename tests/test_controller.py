"""Controllers: evaluation, network matrices (13), versioned JSON files, clear errors."""

import json

import numpy as np
import pytest

import lpvctrl
from lpvctrl import load_controller, published_controller


def test_published_unicycle_polytopic_formula():
    """Ma(rho1) = c1 Ma_max + c2 Ma_min, c1 = (5 - rho1)/10 (MATH §6.2, the pairing as printed)."""
    c = published_controller("unicycle")
    Ma_max = np.array([[-3.9444, 0.7274], [-2.1742, -3.2826]])
    Ma_min = np.array([[-4.0245, -0.8448], [2.5225, -3.2378]])
    for r1 in (-5.0, -1.2, 0.0, 3.3, 5.0):
        np.testing.assert_allclose(c.at([r1, 0.4])["Ma"], (5 - r1) / 10 * Ma_max + (r1 + 5) / 10 * Ma_min, atol=1e-12)


def test_published_vtol_frozen_max_re():
    """MATH §5.2 / §5.6: the column-half reading gives frozen max Re = -0.042."""
    from lpvctrl.certify.dde import spectral_abscissa
    from lpvctrl.model.modal import closed_loop

    p = lpvctrl.load_plant("vtol")
    c = published_controller("vtol")
    worst = max(spectral_abscissa(*(lambda cl: (cl.A1, cl.A2))(closed_loop(p, c.at([r]), [r], lam)), p.delay.tau([r]))
                for r in np.linspace(0, 1, 11) for lam in np.linspace(0, 2, 5))
    assert worst == pytest.approx(-0.042, abs=0.001)


def test_network_matrices_kronecker(vtol):
    c = published_controller("vtol")
    P = vtol.patterns.matrices[0]
    net = c.network_matrices(P, [0.5])
    g = c.at([0.5])
    assert net["Akd"].shape == (16, 16)
    np.testing.assert_allclose(net["Akd"][4:8, 0:4], P[1, 0] * g["Mb"])
    np.testing.assert_allclose(net["Ak"][4:8, 0:4], 0 * g["Ma"])
    np.testing.assert_allclose(net["Dk"][2:4, 1:2], g["Da"])


def test_json_round_trip(tmp_path, synth_unicycle):
    c = synth_unicycle.controller
    f = c.save(tmp_path / "u.json")
    d = load_controller(f)
    rho = [1.3, 0.2]
    for k, v in c.at(rho).items():
        np.testing.assert_array_equal(d.at(rho)[k], v)
    assert d.gamma == c.gamma and d.info["certificate"]["passed"] is True
    assert json.loads(f.read_text())["format"] == "lpvctrl-controller/1"
    assert not list(tmp_path.glob(".*tmp"))  # atomic write leaves no temp file


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_controller(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_controller(bad)
    bad.write_text(json.dumps({"format": "something-else/9"}))
    with pytest.raises(ValueError, match=r"format: expected 'lpvctrl-controller/1', got 'something-else/9'"):
        load_controller(bad)


def test_controller_for_other_plant_rejected(unicycle):
    c = published_controller("vtol")
    with pytest.raises(ValueError, match=r"designed for plant 'vtol'.*the plant 'unicycle'"):
        c.check_plant(unicycle)
    with pytest.raises(ValueError, match=r"rho: expected shape \(1,\)"):
        c.at([0.1, 0.2])


def test_a_controller_pickles_through_its_constructor(synth_toy):
    """Pickling (the test session's shared fixtures, Dask) goes through the constructor: the copy
    equals the original, keeps its read-only gains and is checked again (a damaged pickle is refused)."""
    import pickle
    from types import MappingProxyType

    c = synth_toy.controller
    c2 = pickle.loads(pickle.dumps(c))
    assert c2.gamma == c.gamma and dict(c2.info) == dict(c.info) and c2.plant_data == c.plant_data
    assert all(np.array_equal(c2.gains[k], c.gains[k]) for k in c.gains)
    assert isinstance(c2.gains, MappingProxyType) and not c2.gains["Ma"].flags.writeable
    fn, args = c.__reduce__()
    with pytest.raises(ValueError, match="controller.gamma"):
        fn(*args[:5], -1.0, *args[6:])
