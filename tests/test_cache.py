"""The synthesis cache: hit on the same key, re-done when stale or corrupt."""

import dataclasses
import functools
import json

import pytest

from lpvctrl.synth.cache import cache_key, cached_synthesis


def test_key_depends_on_plant_and_options(tmp_path):
    assert cache_key("unicycle", {"mode": "vertex"}) != cache_key("vtol", {"mode": "vertex"})
    assert cache_key("unicycle", {"mode": "vertex"}) != cache_key("unicycle", {"mode": "grid"})
    # a default spelled out gives the same key as leaving it implicit
    assert cache_key("unicycle", {"mode": "vertex"}) == cache_key("unicycle", {})
    # ... the certificate's default solver too (the examples table names it, the figures did not:
    # one problem, two keys, solved twice in one main job)
    assert cache_key("unicycle", {"certify_solver": "CLARABEL"}) == cache_key("unicycle", {})
    assert cache_key("unicycle", {"certificate": "fast", "certify_solver": "SDPA"}) == \
        cache_key("unicycle", {"certificate": "fast"})
    assert cache_key("unicycle", {"certify_solver": "SDPA"}) != cache_key("unicycle", {})
    with pytest.raises(ValueError, match=r"unknown \['colour'\]"):
        cache_key("unicycle", {"colour": "red"})
    f = tmp_path / "p.toml"
    from lpvctrl.model.plantfile import example_path

    f.write_text(example_path("unicycle").read_text())
    k1 = cache_key(str(f), {})
    f.write_text(example_path("unicycle").read_text().replace("rate = [5.0, 5.0]", "rate = [4.0, 5.0]"))
    assert cache_key(str(f), {}) != k1


@pytest.fixture
def counted_synthesis(monkeypatch, synth_unicycle):
    """The cache's synthesis replaced by the session's (same plant, same options), counting calls:
    a hit must not synthesise, a miss must."""
    import lpvctrl.synth.pipeline as pipeline

    calls = []

    @functools.wraps(pipeline.synthesize)  # the cache reads synthesize()'s signature for its defaults
    def fake(plant, **options):
        assert plant.name == "unicycle" and options.get("mode") == "vertex"
        calls.append(options)
        return dataclasses.replace(synth_unicycle)

    monkeypatch.setattr(pipeline, "synthesize", fake)
    return calls


def test_key_depends_on_the_code(monkeypatch):
    import lpvctrl.synth.cache as cache

    k = cache_key("unicycle", {})
    cache.code_fingerprint.cache_clear()
    monkeypatch.setattr(cache, "NUMERIC_DISTRIBUTIONS", cache.NUMERIC_DISTRIBUTIONS + ("no-such-dist",))
    try:
        assert cache_key("unicycle", {}) != k  # another solver stack, another key
    finally:
        cache.code_fingerprint.cache_clear()
    fp = cache.code_fingerprint()
    assert len(fp) == 64 and set(cache.SOURCE_PACKAGES) >= {"lmi", "synth", "certify"}


def test_the_fingerprint_covers_every_source_file(tmp_path, monkeypatch):
    import lpvctrl.synth.cache as cache

    # a copy of the package with one byte changed in one LMI module gives another fingerprint
    import shutil
    from pathlib import Path

    src = Path(cache.__file__).resolve().parents[1]
    dst = tmp_path / "lpvctrl"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cache, "__file__", str(dst / "synth" / "cache.py"))
    cache.code_fingerprint.cache_clear()
    try:
        a = cache.code_fingerprint()
        f = dst / "lmi" / "analysis.py"
        f.write_text(f.read_text() + "\n# edited\n")
        cache.code_fingerprint.cache_clear()
        assert cache.code_fingerprint() != a
    finally:
        cache.code_fingerprint.cache_clear()


def test_hit_then_corrupt_then_redo(tmp_path, capsys, counted_synthesis):
    c1, h1, hit1 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit1 and h1 and c1.info["certificate"]["passed"]
    c2, h2, hit2 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert hit2 and h2 == h1 and c2.gamma == c1.gamma and len(counted_synthesis) == 1
    (path,) = tmp_path.glob("unicycle-*.json")
    path.write_text(path.read_text()[:100])  # truncated: corrupt
    c3, _, hit3 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit3 and "corrupt" in capsys.readouterr().err and len(counted_synthesis) == 2
    assert c3.gamma == pytest.approx(c1.gamma, rel=1e-6)
    d = json.loads(path.read_text())
    d["info"]["cache_key"] = "0" * 64  # stale
    path.write_text(json.dumps(d))
    _, _, hit4 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit4 and "does not match" in capsys.readouterr().err and len(counted_synthesis) == 3
