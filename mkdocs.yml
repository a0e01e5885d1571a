# The documentation site: `mkdocs build --strict` (offline, warnings are errors).
site_name: momentum-highway
site_description: Momentum-based access and speed control for heterogeneous road traffic, on highway-env
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false            # no web fonts: the site works offline
  features:
    - navigation.tabs
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: false
            separate_signature: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Gallery: gallery.md
  - User guides:
      - guide/index.md
      - Controllers as a library: guide/controllers.md
      - Any highway-env task: guide/highway-env.md
      - Studies and figures: guide/studies.md
      - Engines: guide/engines.md
      - Surrogate safety measures: guide/safety.md
      - Learning agents: guide/learning-agents.md
      - Robustness and sweeps: guide/robustness-sweeps.md
      - Dask clusters: guide/dask.md
      - Modelling choices: guide/modelling.md
  - Results:
      - results/index.md
      - Reproduction at paper size: results/reproduction.md
      - Engines side by side: results/engines.md
      - SUMO cross-check: results/sumo.md
      - Benchmarks: results/benchmarks.md
  - Reference:
      - reference/index.md
      - CLI: reference/cli.md
      - API: reference/api.md
  - About:
      - Contributing and docs: about/contributing.md
      - Changelog: about/changelog.md
