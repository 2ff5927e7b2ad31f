site_name: jaxchute
site_description: A differentiable JAX solver for the Bocquet-Errami-Lubensky model of granular chute flow
docs_dir: docs
site_dir: site
nav:
  - Home: index.md
  - The model: model.md
  - Command line: cli.md
  - Calibration: calibration.md
  - Numerics: numerics.md
  - Results at the paper's parameters: results.md
  - Benchmarks: benchmarks.md
  - API reference: api.md
theme:
  name: mkdocs
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 2
            members_order: source
            show_signature_annotations: true
            separate_signature: true
markdown_extensions:
  - tables
  - toc:
      permalink: true
