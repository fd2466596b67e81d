"""The synthesis cache: hit on the same key, re-done when stale or corrupt."""

import json

import pytest

from lpvctrl.cache import cache_key, cached_synthesis


def test_key_depends_on_plant_and_options(tmp_path):
    assert cache_key("unicycle", {"mode": "vertex"}) != cache_key("vtol", {"mode": "vertex"})
    assert cache_key("unicycle", {"mode": "vertex"}) != cache_key("unicycle", {"mode": "grid"})
    # a default spelled out gives the same key as leaving it implicit
    assert cache_key("unicycle", {"mode": "vertex"}) == cache_key("unicycle", {})
    with pytest.raises(ValueError, match=r"unknown \['colour'\]"):
        cache_key("unicycle", {"colour": "red"})
    f = tmp_path / "p.toml"
    from lpvctrl.plantfile import example_path

    f.write_text(example_path("unicycle").read_text())
    k1 = cache_key(str(f), {})
    f.write_text(example_path("unicycle").read_text().replace("rate = [5.0, 5.0]", "rate = [4.0, 5.0]"))
    assert cache_key(str(f), {}) != k1


def test_hit_then_corrupt_then_redo(tmp_path, capsys):
    c1, h1, hit1 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit1 and h1 and c1.info["certificate"]["passed"]
    c2, h2, hit2 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert hit2 and h2 == h1 and c2.gamma == c1.gamma
    (path,) = tmp_path.glob("unicycle-*.json")
    path.write_text(path.read_text()[:100])  # truncated: corrupt
    c3, _, hit3 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit3 and "corrupt" in capsys.readouterr().err
    assert c3.gamma == pytest.approx(c1.gamma, rel=1e-6)
    d = json.loads(path.read_text())
    d["info"]["cache_key"] = "0" * 64  # stale
    path.write_text(json.dumps(d))
    _, _, hit4 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit4 and "does not match" in capsys.readouterr().err
