site_name: qftopt
site_description: Robust QFT controller and prefilter design as a verified and proved nonlinear program
docs_dir: docs
strict: true
# every broken link or anchor, and every page left out of the nav, fails the strict build
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

extra_css:
  - stylesheets/extra.css

hooks:
  - docs/hooks.py

exclude_docs: |
  hooks.py
  griffe_docstrings.py
  designs/

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - docs/griffe_docstrings.py:InlineParameters
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            heading_level: 2

nav:
  - Home: index.md
  - Tutorial:
      - Your first problem: tutorial/first-problem.md
      - The founding problem: tutorial/founding-problem.md
      - Notebooks: tutorial/notebooks.md
  - Reference:
      - Problem file: reference/problem-file.md
      - DESIGN.json: reference/design-json.md
      - Command line: reference/cli.md
      - Python API: reference/api.md
  - Explanation:
      - How it works: explanation/how-it-works.md
      - Sampled and proved: explanation/sampled-vs-proved.md
      - QFT bounds and figures: explanation/qft-bounds.md
      - Delay loops: explanation/delay-loops.md
      - The actuator simulator: explanation/simulator.md
      - Known limits: explanation/limits.md
  - Benchmarks: benchmarks.md
