# The documentation site: `make docs` builds it strictly into site/ (`make test` runs it).
site_name: ahv-codegen
site_description: Exact feedback-linearised AHV model emitted as standalone C, with a compiled RBF-DSC closed loop
docs_dir: docs
strict: true
exclude_docs: |
  gen/
  results/*.md
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/gen/pages.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            docstring_style: google
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Scenarios: guide/scenarios.md
      - Embedding the C: guide/embedding.md
      - Models: guide/models.md
      - Layout: guide/layout.md
      - Parker's vehicle: parker.md
  - Commands:
      - sim: commands/sim.md
      - campaign: commands/campaign.md
      - margin: commands/margin.md
      - conditions: commands/conditions.md
      - oracle: commands/oracle.md
      - tune: commands/tune.md
      - report: commands/report.md
      - fmu: commands/fmu.md
      - export: commands/export.md
      - pil: commands/pil.md
      - derive: commands/derive.md
      - prebuild: commands/prebuild.md
      - bench: commands/bench.md
      - cruise: commands/cruise.md
  - Theory:
      - The model: model.md
      - The closed loop: closed-loop.md
      - The paper's design rules: theory/design-rules.md
      - The robust controller: theory/robust.md
      - The oracle: oracle.md
      - FMI export: fmi.md
      - On a flight computer: embedded.md
  - Extending: extending.md
  - Reference:
      - Command line: reference/cli.md
      - Exit codes: reference/exit-codes.md
      - Python API: reference/api.md
  - Performance: performance.md
  - Guarantees: guarantees.md
