# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it in the suite;
# `mkdocs serve` to read it locally). Offline: no CDN, no web fonts.
site_name: hsi-render
site_description: Physically based synthetic data for human-scene interaction, with exact ground truth
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
  tools/
hooks:
  - docs/hooks/generated_pages.py
# The offline plugin's search on file:// needs the iframe-worker shim; it would load it from
# unpkg.com, so the npm package's shim (MIT, LICENSE beside it) is served from the site itself.
extra:
  polyfills:
    - assets/iframe-worker-1.0.4/shim.js
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy
plugins:
  - search
  - offline
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: !relative $config_dir
      check_paths: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The sequence manifest:
      - Overview and variation: manifest.md
      - Manifest reference: manifest-reference.md
  - Inputs:
      - "Scenes: glTF, Draco, URDF, 3D-FRONT": scenes.md
      - Motions and datasets: motions.md
      - Characters: characters.md
      - Several people: people.md
  - The camera:
      - B.7 planner and views: camera.md
      - Camera effects: camera-effects.md
  - Outputs:
      - Ground-truth channels and conventions: channels.md
      - Contact and penetration (B.6): contact.md
      - Exports: exports.md
      - The viewer: viewer.md
  - Augmentation (B.5): augmentation.md
  - Batch and Ray: batch.md
  - Files from elsewhere: trust.md
  - Performance:
      - Current figures: performance.md
      - Denoising: denoising.md
  - Reference:
      - Command line: cli.md
      - Python API: api.md
      - Dependencies: dependencies.md
      - Code layout: layout.md
  - Changelog: changelog.md
