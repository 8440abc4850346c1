# The documentation site: `make docs` (mkdocs build --strict into $(BUILD)/site).
site_name: morpinet-data
site_description: Field recordings of a snake-driving robot to MCAP, Parquet training sets and MoRPINet navigation results.
docs_dir: docs
site_dir: build/site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorial: tutorial.md
  - Stages: stages.md
  - Concepts: concepts.md
  - Results and protocols: results.md
  - Foxglove: foxglove.md
  - ROS 2 bags: ros2.md
  - Scaling: scaling.md
  - Errors and faults: errors.md
  - Performance: performance.md
  - Reference:
      - CLI: reference/cli.md
      - Python API: reference/api.md

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

# The performance page's tables, from build/bench/bench.json (or "no bench run yet").
hooks:
  - scripts/bench_table.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # Parameters documented together ("line, col: ...") read as one entry.
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            members_order: source
            heading_level: 3
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
