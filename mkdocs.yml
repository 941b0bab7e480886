# The liptorch documentation site: `make docs` builds it (strictly) into build/site.
# A new page: write docs/<topic>.md (or docs/tutorials/<topic>.md, docs/reference/<stage>.md) and
# add one line under "Tutorials", "Guides" or "Reference" below; `--strict` fails on a page left
# out of the nav, a broken link and a missing reference.
site_name: liptorch
site_description: Speaker-specific 3D lip models from laser range scans, regenerated for every frame of a talking head
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    scheme: default

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

# what `make demo` writes under renders/ is not part of the site (docs/renders links to ../renders)
exclude_docs: |
  renders/demo/
  renders/*.mp4

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.details

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # static analysis only (griffe reads the source): no torch import to build the site
            allow_inspection: false
            # the docstrings are prose with ``literals`` and reST roles, not Google/NumPy sections
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            separate_signature: true
            show_signature_annotations: false
            merge_init_into_class: true
            show_if_no_docstring: true

nav:
  - Home: index.md
  - Install: install.md
  - Tutorials:
      - The command line: tutorials/cli.md
      - From a transcript to a stimulus: tutorials/transcript.md
      - Aligning a recording: align.md
      - Your own talker: own-talker.md
      - Lip kinematics against articulography: kinematics.md
      - Stimulus sets: tutorials/stimulus-sets.md
      - Stimulus sets on a Ray cluster: tutorials/ray.md
      - A real face, the ICT Face Model: tutorials/ict.md
      - Live Link captures: tutorials/live-link.md
      - Python: tutorials/python.md
  - Guides:
      - The method: method.md
      - File formats: formats.md
      - Input limits and errors: limits.md
      - Architecture: architecture.md
      - Package layout and the Python API: package-layout.md
      - Closures, seals and the contact line: seals.md
      - Stimulus sets after faults: stimulus-sets-and-faults.md
      - Benchmarks: benchmarks.md
      - Fit accuracy against Nelder–Mead: fit-accuracy.md
      - Known limits: known-limits.md
      - Writing the docs: contributing-docs.md
  - Reference:
      - reference/index.md
      - errors and settings: reference/core.md
      - io: reference/io.md
      - geometry: reference/geometry.md
      - sources: reference/sources.md
      - fitting: reference/fitting.md
      - registration: reference/registration.md
      - motion: reference/motion.md
      - speech: reference/speech.md
      - animation: reference/animation.md
      - stimuli: reference/stimuli.md
      - render: reference/render.md
      - video: reference/video.md
      - speaking: reference/speaking.md
      - demo: reference/demo.md
      - cli: reference/cli.md
