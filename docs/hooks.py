"""MkDocs hooks of the documentation site (mkdocs.yml ``hooks:``).

- The committed figures and contact sheets under ``renders/`` (and the videos, where a run made
  them) are added to the site as they are, at the same relative paths (``renders/...``), so the
  pages link them without a copy in ``docs/`` and ``mkdocs build --strict`` checks every link.
- A ``<video src="renders/X.mp4">`` whose file is absent (videos are not committed:
  ``renders/*.mp4`` is gitignored) becomes a note that says how to make it.
- The docstrings' Sphinx markup (``:func:`x```, RST literals in their listings) is cleaned in the
  API pages' HTML, so that mkdocstrings shows them as code rather than as markup.
- Pages written in parallel branches (:data:`OPTIONAL_PAGES`) are dropped from the navigation
  while their file does not exist, and a link to such a page is shown as its plain text, so the
  nav and the pages can name them before they land (``mkdocs build --strict`` passes either way).
"""

from __future__ import annotations

import html
import logging
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
log = logging.getLogger("mkdocs.hooks.lpvctrl")

#: what under renders/ the site serves (glob patterns relative to the repository root)
RENDER_GLOBS = ("renders/*.png", "renders/sheets/*.png", "renders/figures/*.png", "renders/campaigns/*.png",
                "renders/*.mp4", "renders/campaigns/*.mp4")
#: nav entries that another branch adds; dropped from the nav while the file is missing
OPTIONAL_PAGES = {"tutorial-own-plant.md", "environments.md", "plant-file.md", "hardening.md",
                  "hold-and-actuators.md"}
#: how each video is made (shown where the file is absent)
VIDEO_COMMANDS = {
    "renders/unicycle_orbit.mp4": "python -m sim.demo  (or: python -m sim.render unicycle --controller "
                                  "renders/controllers/unicycle_physical.json --out renders/unicycle_orbit.mp4)",
    "renders/vtol_gust.mp4": "python -m sim.demo  (or: python -m sim.render vtol --controller "
                             "renders/controllers/vtol_physical.json --out renders/vtol_gust.mp4 --visual-gain 5)",
    "renders/diffdrive_orbit.mp4": "python -m sim.demo  (or: python -m sim.render diffdrive --controller published "
                                   "--out renders/diffdrive_orbit.mp4)",
}
#: Sphinx roles in the docstrings (``:func:`get```), which Markdown renders as ":func:" before the code
_ROLE = re.compile(r":(?:func|class|mod|meth|attr|data|obj|exc|py:\w+):(?=<code>)")
#: RST literal markup (``x``) left inside the docstrings' preformatted blocks
_PRE = re.compile(r"(<pre\b.*?</pre>)", re.S)
_VIDEO = re.compile(r'<video\b[^>]*\bsrc="(?P<src>[^"]+)"[^>]*>.*?</video>', re.S)


def _prune(nav, docs_dir: Path):
    out = []
    for item in nav:
        if isinstance(item, str):
            if item in OPTIONAL_PAGES and not (docs_dir / item).exists():
                log.info("nav: %s not written yet, left out", item)
                continue
            out.append(item)
        elif isinstance(item, dict):
            entry = {}
            for title, value in item.items():
                if isinstance(value, list):
                    value = _prune(value, docs_dir)
                    if not value:
                        continue
                elif isinstance(value, str) and value in OPTIONAL_PAGES and not (docs_dir / value).exists():
                    log.info("nav: %s not written yet, left out", value)
                    continue
                entry[title] = value
            if entry:
                out.append(entry)
        else:
            out.append(item)
    return out


def on_config(config, **kwargs):
    if config.get("nav"):
        config["nav"] = _prune(config["nav"], Path(config["docs_dir"]))
    return config


_LINK = re.compile(r"\[(?P<text>[^\]]+)\]\((?P<page>[\w-]+\.md)(?:#[^)]*)?\)")


def on_page_markdown(markdown, page, config, files, **kwargs):
    docs_dir = Path(config["docs_dir"])

    def sub(m: re.Match) -> str:
        if m.group("page") in OPTIONAL_PAGES and not (docs_dir / m.group("page")).exists():
            return m.group("text")
        return m.group(0)

    return _LINK.sub(sub, markdown)


def on_files(files, config, **kwargs):
    from mkdocs.structure.files import File  # here, so that tests read this module without MkDocs

    for pattern in RENDER_GLOBS:
        for path in sorted(ROOT.glob(pattern)):
            rel = path.relative_to(ROOT).as_posix()
            if files.get_file_from_path(rel) is None:
                files.append(File(rel, src_dir=str(ROOT), dest_dir=config["site_dir"],
                                  use_directory_urls=config["use_directory_urls"]))
    return files


def on_page_content(content, page, config, files, **kwargs):
    def sub(m: re.Match) -> str:
        src = m.group("src")
        if (ROOT / src).exists():
            return m.group(0)
        how = VIDEO_COMMANDS.get(src, "python -m sim.demo")
        return (f'<div class="admonition note"><p class="admonition-title">{html.escape(src)}: not made yet</p>'
                f"<p>Make it with <code>{html.escape(how)}</code>, then rebuild the site.</p></div>")

    content = _VIDEO.sub(sub, content)
    if "doc-contents" in content:  # mkdocstrings output: the docstrings are written for Sphinx
        content = _ROLE.sub("", content)
        content = _PRE.sub(lambda m: m.group(1).replace("``", ""), content)
    return content
