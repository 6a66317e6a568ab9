site_name: slung
site_description: Simulate, control and certify teams of quadrotors carrying a cable-suspended load
repo_name: slung
docs_dir: docs
exclude_docs: |
  _hooks/
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
hooks:
  - docs/_hooks/generate.py
  - docs/_hooks/gallery.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/_hooks/griffe_roles.py:SphinxRoles
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: false
            members_order: source
            filters: ["!^_"]
            heading_level: 3
markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
nav:
  - Home: index.md
  - Getting started:
      - The command line: cli.md
      - What a run writes: outputs.md
      - Scenarios: scenarios.md
      - Gallery: gallery.md
  - The model:
      - The model and the controller: model.md
      - Rigid-body payloads: rigid.md
      - Departures from the paper: departures.md
      - Plug-ins, rows and batches: plugins.md
      - Layout of the code: layout.md
      - Architecture: architecture.md
      - Limits and memory: limits.md
      - Reproducibility: reproducibility.md
      - Running the tests: testing.md
  - Results:
      - Reproducing the paper's case: paper.md
      - Allocation: allocation.md
      - Controllers: controllers.md
      - Real-world effects: realworld.md
      - Faults and the hand-over: faults.md
      - Gains that fit the hardware: hardware-gains.md
      - Robustness: robustness.md
      - Certification and tuning: certification.md
      - Sweeps: sweeps.md
      - Cross-check against MuJoCo: crosscheck.md
      - Speed: speed.md
  - How-to:
      - Render a video: howto/video.md
      - Replay in the browser: howto/replay.md
      - Export to MATLAB or CSV: howto/export.md
      - Parameter sweeps: howto/sweeps.md
      - Real-world effects: howto/realworld.md
      - Tension allocations: howto/allocations.md
      - Controllers: howto/controllers.md
      - Derivatives of a run: howto/gradients.md
      - Learning environment: howto/learning.md
  - Reference:
      - Configuration: reference/config.md
      - Commands: reference/cli.md
      - Python API: reference/api.md
