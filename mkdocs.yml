site_name: regen
site_description: Regenerative brake blending for dual-motor EVs — a Gymnasium env, the paper's DP, BC and PPO agents
docs_dir: docs
theme:
  name: material
  features: [navigation.sections, content.code.copy]
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            members_order: source
markdown_extensions:
  - tables
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:  # --8<-- includes a tested file (examples/) instead of a copy
      base_path: [.]
      check_paths: true
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: info
    absolute_links: info
nav:
  - Home: index.md
  - The environment:
      - API and the env manual: api.md
      - Pedal profiles: profiles.md
      - Contracts and validation: contracts.md
      - Use from other RL code: integrations.md
      - Command line: cli.md
  - The model:
      - Equations and integration: model.md
      - How we read the paper: reading.md
      - The DP: dp.md
  - Agents and results:
      - The DP and the learned agents: agents.md
      - Off the training distribution: generalisation.md
      - Reproducing the paper: reproduction.md
      - Speed: speed.md
      - Past one machine (Ray): cluster.md
  - Experiment log:
      - 2026-12-13 learned agents: log/2026-12-13-learned-agents.md
      - 2026-12-15 physics: log/2026-12-15-physics.md
      - 2026-12-15 to 12-25 off the training distribution: log/2026-12-15-generalisation.md
      - 2026-12-15 to 12-25 speed, run by run: log/2026-12-15-speed.md
