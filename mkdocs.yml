site_name: sff_jax
site_description: >-
  A JAX-accelerated, differentiable trajectory optimiser for satellite formation flying:
  LQR, SDRE, MPSP, G-MPSP and LQR + NN on eccentric chiefs, at large separations, under J2.
docs_dir: docs
site_dir: build/site  # build/ is ignored by git
repo_name: sff-jax/sff_jax
repo_url: https://github.com/sff-jax/sff_jax
edit_uri: edit/main/docs/

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions and errata: conventions.md
  - Models and their accuracy: models.md
  - Methods:
      - LQR: methods/lqr.md
      - SDRE (infinite time): methods/sdre.md
      - Finite-time SDRE: methods/fsdre.md
      - MPSP: methods/mpsp.md
      - G-MPSP: methods/gmpsp.md
      - LQR + NN: methods/lqr-nn.md
      - Control limits: methods/limits.md
  - Guidance under errors: guidance.md
  - Minimum-fuel transfers: fuel.md
  - Gradients: gradients.md
  - Scenario file: scenario-file.md
  - Sweeps and results: sweeps.md
  - Writing your own model: user-models.md
  - Runtime, devices, memory: runtime.md
  - Command line: cli.md
  - Python API: api.md
  - Performance: performance.md
  - Notebooks:
      - notebooks/index.md
      - 01 Dynamics: notebooks/01_dynamics.ipynb
      - 02 LQR and SDRE: notebooks/02_lqr_sdre.ipynb
      - 03 MPSP and G-MPSP: notebooks/03_mpsp_gmpsp.ipynb
      - 04 Monte-Carlo sweeps: notebooks/04_sweeps.ipynb
      - 05 Gradients: notebooks/05_gradients.ipynb
      - 06 LQR + NN: notebooks/06_lqr_nn.ipynb
      - 07 Your own model: notebooks/07_user_model.ipynb
      - 08 Control limits: notebooks/08_control_limits.ipynb
      - 09 Guidance under errors: notebooks/09_guidance.ipynb
      - 10 Minimum-fuel transfers: notebooks/10_fuel.ipynb

theme:
  name: material
  font: false  # no web fonts: the site reads offline
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - toc.follow
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/weather-sunny
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false  # the notebooks are stored without outputs; the test suite runs them
      include_source: true
      cache_dir: build/mkdocs-jupyter  # converted notebooks, keyed by content; build/ is ignored
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe_values.py:FieldDefaults  # fields show their defaults, not eqx.field(...)
            docstring_style: null
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: true
            show_signature_annotations: true
            separate_signature: true
            line_length: 80  # wraps signatures: formatted by ruff (or black), in the docs extra
            signature_crossrefs: false
            members_order: source
            filters: ["!^_"]
            heading_level: 3
            merge_init_into_class: true
            show_if_no_docstring: true

hooks:
  - docs/hooks.py

exclude_docs: |
  hooks.py
  griffe_values.py

watch:
  - sff_jax
  - notebooks
  - examples
  - README.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
