# The documentation site: python3 -m venv .venv && .venv/bin/pip install -e '.[docs]' && .venv/bin/mkdocs build --strict
# (or `mkdocs serve`). Generated blocks in the pages come from docs/gen_pages.py; docs/hooks.py adds the
# committed figures under renders/ to the site without copying them into docs/.
site_name: lpvctrl
site_description: Certified distributed LPV output-feedback control with delay and switching topology, with MuJoCo physics
docs_dir: docs
site_dir: build/site
use_directory_urls: false
exclude_docs: |
  gen_pages.py
  hooks.py
  __pycache__/
hooks:
  - docs/hooks.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
extra_css:
  - stylesheets/extra.css
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - attr_list
  - md_in_html
  - pymdownx.superfences
  - pymdownx.details
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 3
            members_order: source
            show_signature_annotations: true
            separate_signature: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your own plant: tutorial-own-plant.md
  - Guide:
      - What a γ covers: certificate.md
      - Network simulation: netsim.md
      - Physics and robots: physics.md
      - Physics with hold and actuators: hold-and-actuators.md
      - Environments (PettingZoo, Gymnasium): environments.md
      - Campaigns and the falsifier: campaigns.md
      - Videos and recordings: videos.md
      - Gallery: gallery.md
  - Reference:
      - Command line: cli.md
      - The contract: contract.md
      - Plant file format: plant-file.md
      - Hardening (refusals): hardening.md
      - Results and benchmarks: results.md
      - Python API: api.md
      - Architecture: architecture.md
