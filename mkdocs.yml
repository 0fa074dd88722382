# The documentation site: the guides in docs/ and an API reference generated from the docstrings
# (mkdocstrings). `.ci/run` builds it with --strict, so a docstring that does not parse, or a
# reference page naming something that no longer exists, fails CI.
site_name: noisy-agents
docs_dir: docs
strict: true
validation:
  # The guides link to files outside docs/ (examples/, the README), which a site cannot hold.
  links:
    not_found: info
    unrecognized_links: info
nav:
  - Home: index.md
  - Guides:
      - Environments that hear: hearing-envs.md
      - Billiard: billiard.md
      - Sound features: sound-features.md
      - What a game's sounds mean: sounds.md
      - AEP: aep.md
      - Baselines: baselines.md
      - "See, Hear, Explore": audio-visual.md
      - Fair comparisons: fair-comparisons.md
      - Write your own intrinsic reward: own-reward.md
      - Integrations (SB3, step loops): integrations.md
      - Experiments and sweeps: experiments.md
      - Code map: code-map.md
  - Results:
      - The committed record: results.md
      - Early results: early-results.md
  - API reference:
      - Environments: api/envs.md
      - Audio: api/audio.md
      - The intrinsic side: api/intrinsic.md
      - Rewards: api/rewards.md
      - Agent: api/agent.md
      - Runs and config: api/runs.md
      - Experiments: api/experiments.md
      - Integrations: api/integrations.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            members_order: source
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
