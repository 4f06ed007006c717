site_name: khepera-twin
site_description: The Khepera IV safe-circumnavigation twin, as a Python library and a command line
repo_url: ""
docs_dir: docs
site_dir: logs/site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Python API: api.md
  - Architecture: architecture.md
  - Laws: laws.md
  - Estimators: estimators.md
  - Recordings: recordings.md
  - Sweeps: sweeps.md
  - Lab: lab.md
  - Robot protocol: robot-protocol.md
  - Sim to real: sim-to-real.md
  - Ranging finding: ranging-finding.md
  - Robust law: robust-law.md
  - Theorem 6: theorem6.md
  - Moving target: moving-target.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            separate_signature: true
            show_signature_annotations: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
