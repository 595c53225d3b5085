site_name: safe-envs
site_description: >-
  Gymnasium environments for safety-critical control with their control-affine models,
  CBF/CLF/HJ safety filters, Stable-Baselines3 training and evaluation.
docs_dir: docs
site_dir: site
exclude_docs: |
  _ext/
strict: true

theme:
  name: material
  features:
    - navigation.sections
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
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_ext/example_sections.py
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2

nav:
  - Home: index.md
  - Environments: environments.md
  - Adding an environment: adding-an-environment.md
  - The certified region: certified-region.md
  - The certified region, mapped: region-map.md
  - "Proofs: interval branch-and-bound": proofs.md
  - The safety filter and controllers: safety-filter.md
  - Vector envs and the batched shield: vector-envs.md
  - Shield a MuJoCo robot: mujoco.md
  - Training: training.md
  - Residual agents: residual-agents.md
  - 'Shield or constrained RL?': constrained-rl.md
  - Sweeps on a cluster: sweeps.md
  - Evaluation and the zoo: evaluation.md
  - Reachability: reachability.md
  - Benchmarks: benchmarks.md
  - Tests: testing.md
  - History: history.md
  - API reference:
      - api/index.md
      - Core: api/core.md
      - Environments: api/envs.md
      - Vector envs and reachability: api/vector.md
      - Safety filter and shields: api/filter.md
      - Controllers, HJ, certification: api/controllers.md
      - Training and evaluation: api/train_eval.md
