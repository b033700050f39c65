# The qdot documentation site: `mkdocs build --strict` (tests/docs/test_docs_build.py runs it), or
# `mkdocs serve` to read it locally. Dependencies: pip install -e '.[docs]' -c constraints.txt
site_name: qdot
site_description: Offline RL with Wasserstein regularisation through optimal-transport maps (Q-DOT), with IQL and baselines, in JAX.
docs_dir: docs
# Files under docs/ that are not pages: the build's own extensions (docs/_ext)
exclude_docs: |
  _ext/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: indigo

# A strict build fails on every warning; these make broken links, broken anchors, absolute links
# and pages left out of the nav warnings too.
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      # `--8<-- "PATH"` includes a file of the repository (RESULTS.md); a missing file fails the build
      base_path: [!relative $config_dir]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

# Renders the tutorial's jupytext script as a page
hooks:
  - docs/_ext/percent_script.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # griffe reads the source statically: the build imports neither qdot nor JAX
            allow_inspection: false
            docstring_style: google
            # Sphinx roles in docstrings become checked cross-references
            extensions:
              - docs/_ext/sphinx_roles.py:SphinxRoles
            filters: ["!^_"]
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_if_no_docstring: true
            show_root_full_path: true
            show_root_heading: true
            show_signature_annotations: true
            show_source: false
            show_symbol_type_heading: true
            signature_crossrefs: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorial: tutorials/compare_qdot_iql.md
  - Data:
      - data/index.md
      - Generated datasets: data/generated.md
      - D4RL-matched datasets: datasets.md
      - D4RL files: data/d4rl.md
      - Minari datasets: data/minari.md
      - Your own HDF5 file: data/own-file.md
      - What qdot refuses: data/refusals.md
  - Algorithms:
      - algorithms/index.md
      - Q-DOT: algorithms/qdot.md
      - IQL: algorithms/iql.md
      - AdvW: algorithms/advw.md
      - BC: algorithms/bc.md
      - 10%BC: algorithms/pbc.md
      - TD3+BC: algorithms/td3bc.md
      - CQL: algorithms/cql.md
      - DT: algorithms/dt.md
  - Scoring: scoring.md
  - Experiments: experiments.md
  - Results and speed:
      - results/index.md
      - Table 1: results/table1.md
      - Table 1 (D4RL-matched, in progress): results/table1_d4rl.md
      - Speed: results/speed.md
  - Architecture: ARCHITECTURE.md
  - API reference:
      - reference/index.md
      - qdot, errors, command: reference/top.md
      - qdot.envs: reference/envs.md
      - qdot.data: reference/data.md
      - qdot.networks: reference/networks.md
      - qdot.agents: reference/agents.md
      - qdot.behaviour: reference/behaviour.md
      - qdot.training: reference/training.md
      - qdot.experiments: reference/experiments.md
  - Contributing: contributing.md
