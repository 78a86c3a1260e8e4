# The documentation site: `bash tools/bootstrap.sh docs` builds it into site/;
# tests/test_docs_site.py builds it with --strict (no broken link, no missing reference).
# The pages are the repository's own Markdown and notebooks, read in place, and two pages
# generated at build time (the CLI and the Python API): tools/docs_site.py.
site_name: hitab_dsl
site_description: Train hierarchical agent and swarm behaviors from demonstration (HiTAB)
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

hooks:
  - tools/docs_site.py

validation:
  omitted_files: warn      # a page left out of the nav fails the strict build
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight:        # Pygments, with the package's `hfa` lexer (entry point)
      pygments_lang_class: true  # <div class="language-hfa highlight">
  - pymdownx.superfences

plugins:
  - search
  - mkdocs-jupyter:
      execute: false           # shown as stored; the suite runs them (tests/test_notebooks.py)
      include_source: false
      cache: false             # nothing written into the checkout
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            extensions:
              - tools/docs_site.py:RstDocstrings   # the docstrings' reST forms as Markdown
            show_source: false
            members_order: source
            heading_level: 3

nav:
  - Home: index.md
  - The language: language.md
  - Semantics: semantics.md
  - Training: training.md
  - Worlds: worlds.md
  - Fidelity to the paper: fidelity.md
  - The batched engine: engine.md
  - Experiments: experiments.md
  - Notebooks:
      - notebooks.md
      - notebooks/01-language-tour.ipynb
      - notebooks/02-training-in-the-panel.ipynb
      - notebooks/03-controllers-and-swarms.ipynb
      - notebooks/04-experiments.ipynb
      - notebooks/05-patrol.ipynb
  - Editors: editors.md
  - Glossary: glossary.md
  - The paper's libraries: library.md
  - Benchmarks: benchmarks.md
  - Command-line reference: cli.md
  - Python API: api.md
