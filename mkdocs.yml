# The documentation site: `make docs` builds it (`mkdocs build --strict`), `make docs-serve`
# serves it with live reload. The API pages are rendered by mkdocstrings from the docstrings,
# read statically by griffe: building the site imports neither torch nor the package.
site_name: vorl-trl
site_description: >-
  VORL-EXPLORE multi-robot exploration in dynamic environments: batched PyTorch grid worlds,
  TorchRL training, Hydra evaluation
repo_url: https://github.com/vorl-trl/vorl-trl
repo_name: vorl-trl/vorl-trl
edit_uri: ""
copyright: MIT licence, vorl-trl contributors

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_submodules: true
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            docstring_style: null
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

# A page missing from the nav, or a link to a page or anchor that does not exist, is a warning,
# and `mkdocs build --strict` (make docs, tests/docs/test_site.py) turns warnings into errors.
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The world: concepts/world.md
      - Allocation: concepts/allocation.md
      - The hybrid and its gate: concepts/hybrid.md
      - Communication: concepts/communication.md
      - Choices the spec leaves open: concepts/choices.md
  - How-to:
      - Train the reactive policy: howto/train-policy.md
      - Train DHC and PICO: howto/train-dhc.md
      - Run experiments and sweeps: howto/sweeps.md
      - Launchers and clusters: howto/launchers.md
      - Use a GPU: howto/gpu.md
      - Failure and recovery: howto/failure-recovery.md
      - Your own TorchRL algorithm: howto/own-algorithm.md
      - TorchRL, PettingZoo and loggers: howto/torchrl.md
      - BenchMARL: howto/benchmarl.md
      - Animations: howto/animations.md
  - API reference:
      - api/index.md
      - vorl_trl (core): api/core.md
      - vorl_trl.env: api/env.md
      - vorl_trl.planning: api/planning.md
      - vorl_trl.allocation: api/allocation.md
      - vorl_trl.execution: api/execution.md
      - vorl_trl.training: api/training.md
      - vorl_trl.evaluation: api/evaluation.md
      - vorl_trl.cli: api/cli.md
      - Layout: reference/layout.md
  - Experiments:
      - experiments/index.md
      - How choices were made: experiments/selection-protocol.md
      - The reactive policy: experiments/reactive-policy.md
      - The fidelity gate: experiments/gate-design.md
      - The executors' rules: experiments/executor-rules.md
      - The dead-end rule: experiments/no-path.md
      - The learned baselines: experiments/learned-baselines.md
      - Limited communication: experiments/communication.md
      - Negative results: experiments/negative-results.md
  - Models:
      - models/index.md
      - rl_policy: models/rl_policy.md
      - gate_warm_vorl: models/gate_warm_vorl.md
      - gate_warm: models/gate_warm.md
      - mats_lp_prior: models/mats_lp_prior.md
      - dhc_policy: models/dhc_policy.md
      - pico_policy: models/pico_policy.md
  - Results:
      - results/index.md
      - Table I: results/table1.md
      - Table II: results/table2.md
      - Coupling ablation: results/ablation_coupling.md
      - Allocator scaling: results/allocator_scaling.md
      - Factory: results/factory.md
      - Communication robustness: results/comm_robustness.md
  - Performance: performance.md
  - Specification: spec.md
  - Contributing: contributing.md
  - Changelog: changelog.md
