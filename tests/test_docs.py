"""The documentation stays true to its sources: every generated block of README.md and docs/*.md
(measured tables from bench/results/*.json and renders/, the CLI reference from the argparse
parsers, the module map from the docstrings) matches what docs/gen_pages.py makes of them now;
every page the nav names exists; every relative link and image resolves. Fast: no MkDocs build
(.ci/run builds the site with ``mkdocs build --strict``)."""

import ast
import json
import re
import shutil
from pathlib import Path

import pytest
from helpers import load_file_module

ROOT = Path(__file__).resolve().parents[1]


def _module(name: str):
    return load_file_module(ROOT / "docs" / f"{name}.py", f"_docs_{name}")


@pytest.fixture(scope="module")
def gen():
    return _module("gen_pages")


def test_generated_blocks_are_current(gen):
    stale = gen.stale(ROOT)
    assert not stale, f"stale generated blocks in {stale}: run `python docs/gen_pages.py` and commit the pages"


def test_every_generator_is_used_and_every_page_block_known(gen):
    used = set()
    for p in gen.pages(ROOT):
        used |= set(re.findall(r"<!-- BEGIN generated: ([\w-]+) ", p.read_text()))
    assert used <= set(gen.GENERATORS), sorted(used - set(gen.GENERATORS))
    assert set(gen.GENERATORS) <= used, f"generators no page uses: {sorted(set(gen.GENERATORS) - used)}"
    with pytest.raises(ValueError, match="unknown generated block 'nope'"):
        gen.render(gen.BEGIN.format(name="nope") + "\nx\n" + gen.END.format(name="nope"), ROOT, "page.md")


def test_a_changed_benchmark_file_makes_its_table_stale(gen, tmp_path):
    """The check can fail: a new figure in bench/results changes the block, and --check sees it."""
    (tmp_path / "bench" / "results").mkdir(parents=True)
    data = json.loads((ROOT / "bench/results/synthesis.json").read_text())
    page = "# p\n\n" + gen.BEGIN.format(name="synthesis-speed") + "\n" + gen.END.format(name="synthesis-speed") + "\n"
    (tmp_path / "bench/results/synthesis.json").write_text(json.dumps(data))
    current = gen.render(page, tmp_path)
    assert current == gen.render(page, ROOT)  # the same sources give the same text
    old = data["fast"][0]["gamma_certified"]
    data["fast"][0]["gamma_certified"] = 0.98765
    (tmp_path / "bench/results/synthesis.json").write_text(json.dumps(data))
    changed = gen.render(page, tmp_path)
    assert changed != current and "0.9877" in changed and "0.9877" not in current
    assert gen.g(old) in current
    # and the whole-tree check names the stale page
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text("# r\n")
    (tmp_path / "docs" / "p.md").write_text(current)
    assert gen.stale(tmp_path) == ["docs/p.md"]


def test_cli_reference_covers_every_command(gen):
    """A new lpvctrl subcommand appears by itself; a new ``python -m sim.X`` entry point must be
    added to gen_pages.SIM_ENTRY_POINTS."""
    entry = set()
    for p in sorted((ROOT / "sim").glob("*.py")):
        if p.name.startswith("_"):
            continue
        tree = ast.parse(p.read_text())
        has_main = any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)
        if has_main and '__name__ == "__main__"' in p.read_text():
            entry.add(f"sim.{p.stem}")
    assert entry == set(gen.SIM_ENTRY_POINTS)
    text = (ROOT / "docs" / "cli.md").read_text()
    from lpvctrl.app.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    for name in sub.choices:
        assert f"### `lpvctrl {name}`" in text
    for mod in gen.SIM_ENTRY_POINTS:
        assert f"### `python -m {mod}`" in text


def _nav_pages() -> list[str]:
    return re.findall(r":\s*([\w./-]+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.M)


def test_nav_pages_exist_or_are_announced():
    hooks = _module("hooks")
    pages = _nav_pages()
    assert "index.md" in pages and "cli.md" in pages
    missing = [p for p in pages if not (ROOT / "docs" / p).exists()]
    assert set(missing) <= hooks.OPTIONAL_PAGES, f"nav names pages that do not exist: {missing}"
    orphans = sorted(p.name for p in (ROOT / "docs").glob("*.md") if p.name not in pages)
    assert not orphans, f"pages not in mkdocs.yml's nav: {orphans}"


_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", ["README.md", *sorted(p.name for p in (ROOT / "docs").glob("*.md"))])
def test_relative_links_resolve(page):
    """Every relative link and image of a page names a file: docs pages link renders/ files as if
    they lay in docs/ (docs/hooks.py serves them at that path), and other pages by name."""
    path = ROOT / page if page == "README.md" else ROOT / "docs" / page
    hooks = _module("hooks")
    bad = []
    for target in _LINK.findall(path.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        rel = target.split("#")[0]
        if not rel:
            continue
        base = ROOT if (page == "README.md" or rel.startswith("renders/")) else ROOT / "docs"
        if not (base / rel).exists() and Path(rel).name not in hooks.OPTIONAL_PAGES:
            bad.append(target)
    assert not bad, f"{page}: links to missing files {bad}"


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200
