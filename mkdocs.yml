# The ibrl documentation: `mkdocs build --strict` (offline; warnings are errors).
# Every code block of docs/*.md also runs under pytest: see tests/test_docs.py.
site_name: ibrl
site_description: Instance-based reinforcement learning under partial observability
docs_dir: docs
strict: true
use_directory_urls: true
theme:
  name: mkdocs
  highlightjs: false   # no CDN: the site works offline; Pygments highlights at build time
  navigation_depth: 3
nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Concepts: concepts.md
  - Coming from Stable-Baselines3: from_sb3.md
  - Tutorials:
      - NSM on McCallum's maze: tutorials/nsm_mccallum_maze.md
      - "USM: Utile Suffix Memory": tutorials/usm.md
      - Your own metric: tutorials/custom_metric.md
      - The Khepera experiment: tutorials/khepera.md
      - Sweeps and launchers: tutorials/sweeps.md
      - Reflex and learner on highway-env: tutorials/highway.md
      - "The Python API: train, log, save, load": tutorials/python_api.md
  - Reliability: reliability.md
  - Benchmarks: benchmarks.md
  - Results:
      - "Which code made these figures": results/README.md
      - Khepera comparison: results/khepera/README.md
      - "Khepera report: the paper room": results/khepera/paper/report.md
      - "Khepera report: the shadow room": results/khepera/shadow/report.md
      - "Khepera: longer training": results/khepera/longer/report.md
      - POMDP comparison table: results/comparison/README.md
      - "POMDP comparison: full report": results/comparison/report.md
      - "POMDP comparison: USM, NSM, WNNM": results/comparison/usm/report.md
      - "Continuous observations: CartPole, Khepera, highway-env": results/continuous/README.md
      - "POPGym: RepeatFirst, RepeatPrevious and the Easy tasks": results/popgym/README.md
      - "bsuite memory_len": results/bsuite/README.md
      - "bsuite memory_len: full report": results/bsuite/report.md
      - "MiniGrid Memory": results/minigrid/README.md
      - "MiniGrid Memory: full report": results/minigrid/report.md
      - "MiniGrid Memory: 10⁵ steps, full report": results/minigrid/1e5/report.md
      - "POPGym: the recurrent deep baseline (RecurrentPPO)": results/popgym/deep_baseline.md
  - API reference: api.md
exclude_docs: |
  img/*.py
  results/continuous/*.py
  api_src/
  results/popgym/*.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.superfences
plugins:
  - search
