site_name: phongval
site_description: How far is the classic Phong illumination model from physically based light transport?
docs_dir: docs
site_dir: docs_site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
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
            show_submodules: false
            members_order: source
            heading_level: 3
            filters: ["!^_"]
nav:
  - Home: index.md
  - Set-up: setup.md
  - Command line: cli.md
  - Conventions and file formats: formats.md
  - Scenes: scenes.md
  - What the reports show: reports.md
  - Just enough samples: spp_auto.md
  - phongval's own cost: performance.md
  - Phong inside Mitsuba: mitsuba.md
  - Batch validation: batch.md
  - Measured figures: figures.md
  - Testing: testing.md
  - Architecture: architecture.md
  - API reference: api.md
  - Changelog: changelog.md
