# The docs site: how-to pages, results, and an API reference read from the docstrings.
#   .venv/bin/mkdocs build --strict      (CI: make docs; a broken link or reference fails)
#   .venv/bin/mkdocs serve               (browse at http://127.0.0.1:8000)
site_name: semial
site_description: Semi-supervised active learning of robot vision with adaptive informative path planning
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - How semial is built: architecture.md
  - How-to:
      - Run folders and watching runs: how-to/runs.md
      - Your own data: how-to/own-data.md
      - Sweeps: how-to/sweeps.md
      - Extending semial: how-to/extend.md
      - Python versions and the lock: how-to/python-versions.md
  - API reference:
      - sim3d: api/sim3d.md
      - semial.campaign: api/campaign.md
      - semial.labelling and storage: api/labelling.md
      - semial.analysis and continual: api/analysis.md
      - semial.mapping and planning: api/mapping.md
      - semial.model and training: api/model.md
      - semial.sweep: api/sweep.md
validation:
  nav:
    omitted_files: info
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: info
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            members_order: source
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
