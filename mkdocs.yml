site_name: granmix
site_description: Cluster kinetics of granular mixing (McCoy & Madras, AIChE J. 2005)
repo_name: granmix
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    scheme: default
    primary: blue grey

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Theory: theory.md
  - Commands:
      - solve: commands/solve.md
      - paper: commands/paper.md
      - distribution: commands/distribution.md
      - fit: commands/fit.md
      - compare: commands/compare.md
      - particles: commands/particles.md
      - map: commands/map.md
      - example: commands/example.md
      - explore: explore.md
  - Tutorials:
      - 1. The paper in 10 minutes: tutorials/t1_paper.py
      - 2. A real mixer in physical units: tutorials/t2_physical.py
      - 3. DEM to rate law: tutorials/t3_dem.py
      - 4. Beyond the paper: tutorials/t4_beyond.py
      - 5. A parameter map: tutorials/t5_map.py
  - Paper reproduction: paper.md
  - Benchmarks: benchmarks.md
  - API reference:
      - granmix: reference/granmix.md
      - model and result: reference/model.md
      - solvers: reference/solvers.md
      - physical units: reference/physical.md
      - metrics: reference/metrics.md
      - fit: reference/fit.md
      - particles: reference/particles.md
      - maps: reference/sweep.md
      - distribution: reference/distribution.md
      - example data: reference/example_data.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocs-jupyter:
      include: ["tutorials/*.py"]
      execute: !ENV [GRANMIX_DOCS_EXECUTE, true]
      allow_errors: false
      cache: false  # execute against the current code on every build, never stale outputs
      include_source: true
      kernel_name: python3
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
