# The users' manual: `make docs` builds it into site/ (mkdocs build --strict); the test
# command builds it too, so a broken link or a page missing from the nav fails.
site_name: womd-cpbp
site_description: WOMD tooling for conditional predictive behaviour planning with IRL
docs_dir: docs
site_dir: site
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: false
            show_submodules: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Data engineers:
      - womd-prep: data/womd-prep.md
      - Stage jobs: data/stage-jobs.md
      - The maps stage: data/maps.md
      - The tensor cache: data/cache.md
      - Cards, pictures, explorer: data/cards-and-pictures.md
      - Scaling out and buckets: data/scaling-out.md
      - Guarantees: data/guarantees.md
  - Analysts: analyst.md
  - Researchers:
      - Training the CMP network: research/training.md
      - The network and the plan: research/network.md
      - Studies: research/studies.md
      - Learning the cost: research/irl.md
      - Planning: research/planning.md
      - Planning at power: research/power.md
      - The closed loop: research/closed-loop.md
      - The synthetic world: research/synthetic-world.md
      - Reading scenarios in Python: research/reading-scenarios.md
  - Results:
      - Planning at power: power/report.md
      - Power, per seed:
          - Recovery: power/recovery.md
          - Planning, seed 1: power/planning_seed1.md
          - Planning, seed 2: power/planning_seed2.md
          - Planning, seed 3: power/planning_seed3.md
          - Planning with CMP, seed 1: power/planning_cmp_seed1.md
          - Planning with CMP, seed 2: power/planning_cmp_seed2.md
          - Planning with CMP, seed 3: power/planning_cmp_seed3.md
          - Closed loop: power/closed_loop.md
          - Closed loop with CMP: power/closed_loop_cmp.md
      - The network's prediction: network/prediction.md
      - The network's planning: network/planning.md
      - The fusion experiment: fusion_experiment.md
      - Planning (demo world): planning/planning.md
      - Closed loop, synthetic: closed_loop/closed_loop.md
      - Closed loop, logs: closed_loop/closed_loop_logs.md
      - Closed loop, a synthetic world's logs: closed_loop/synthetic_logs/closed_loop_logs.md
  - Benchmarks: benchmarks.md
  - Development: development.md
  - API reference:
      - womd_tools: reference/womd_tools.md
      - cpbp: reference/cpbp.md
