# The documentation site: `mkdocs build --strict` (offline, warnings are errors).
site_name: momentum-highway
site_description: Momentum-based access and speed control for heterogeneous road traffic, on highway-env
docs_dir: docs
site_dir: site
strict: true
# Pages as page.html, not page/index.html, and the search index inlined (the offline plugin):
# the built site works opened from disk (file://), links and search included.
use_directory_urls: false

extra_css:
  - stylesheets/extra.css
  - javascripts/katex/katex.min.css

# Math: pymdownx.arithmatex keeps the TeX, the vendored KaTeX typesets it (offline, no CDN).
extra_javascript:
  - javascripts/katex/katex.min.js
  - javascripts/katex/contrib/auto-render.min.js
  - javascripts/katex-init.js

extra:
  # The offline plugin's web-worker shim, from the site itself (not a CDN): search from disk.
  polyfills:
    - javascripts/iframe-worker.js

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
  - pymdownx.highlight:
      # ```console blocks hold commands that are shown, not run (tests/test_docs.py): highlight
      # them as shell commands, not as a session's grey output (they carry no prompt).
      extend_pygments_lang:
        - name: console
          lang: bash
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - offline
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            docstring_section_style: table
            merge_init_into_class: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            show_signature: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            line_length: 88
            scoped_crossrefs: true
            filters: public
            inherited_members: false
            heading_level: 3

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Gallery: gallery.md
  - Environments:
      - envs/index.md
      - momentum-overtake-v0: envs/momentum-overtake-v0.md
      - momentum-access-v0: envs/momentum-access-v0.md
      - momentum-combined-v0: envs/momentum-combined-v0.md
      - Wrapped stock tasks: envs/stock-tasks.md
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
      - Troubleshooting and FAQ: guide/troubleshooting.md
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
      - Public API: reference/public-api.md
  - About:
      - Contributing and docs: about/contributing.md
      - Changelog: about/changelog.md
