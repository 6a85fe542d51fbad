# The documentation site: `pip install -e '.[docs]' && mkdocs build --strict` (or `mkdocs serve`).
site_name: uavwind
site_description: Monte Carlo evaluation of real-time second-order wind-energy guidance for UAVs, vectorized with JAX
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/check_reference.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - gen-files:
      scripts:
        - docs/hooks/generate.py
  - literate-nav:
      nav_file: SUMMARY.md
  - mkdocs-jupyter:
      include: ["tutorials/*.py"]
      execute: !ENV [UAVWIND_DOCS_EXECUTE, true]  # false: a quick preview (CI executes them)
      allow_errors: false
      include_source: true
      cache: false  # every build executes them against the code as it is
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_if_no_docstring: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Concepts: concepts.md
      - Wind models: wind.md
      - Strategies: strategies.md
      - Sensors and estimation: sensors.md
      - Optimal control and the bound: optimal.md
      - Sweeps, results and figures: sweeps.md
      - Reproducibility, resume and clusters: clusters.md
      - Performance: performance.md
      - Extending uavwind: extending.md
      - Layout: layout.md
  - Tutorials:
      - The paper in ten minutes: tutorials/paper_in_ten_minutes.py
      - Your own strategy in turbulence: tutorials/your_own_strategy.py
      - Checking a Hessian by autodiff: tutorials/checking_a_hessian.py
  - Reference:
      - Configuration: configuration.md
      - API: reference/api/
  - Results:
      - Report: report.md
      - Notes on the paper: NOTES.md
