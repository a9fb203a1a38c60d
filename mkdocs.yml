site_name: agrisort-logs
site_description: Count grape bunches per vineyard row from ROS / MCAP field recordings (AgriSORT tracking)
docs_dir: docs
site_dir: site  # ignored by git; CI builds into a temporary folder (--site-dir)
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
validation:  # a broken link or anchor fails the strict build
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Installation and tests: install.md
  - Using it:
      - What comes out: outputs.md
      - How process works: process.md
      - Rows, yield and sizes: rows.md
      - Detecting with a model: model.md
      - batch and Ray: batch.md
      - convert, track, eval, demo: convert.md
      - Exit codes, JSON and completion: exit-codes.md
      - What is promised: guarantees.md
      - Command reference: commands.md
  - The tracker:
      - Presets and options: presets.md
      - Cross-validation: cross-validation.md
      - Benchmarks: benchmarks.md
  - Developers:
      - From Python: python.md
      - Layout: layout.md
      - Dependencies: dependencies.md
