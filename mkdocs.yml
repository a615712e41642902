site_name: Sliding-mode neuro-controller as FMI co-simulation components
site_description: The controller of Yildiz, Šabanović and Abidi (2007) and its plants as FMI 2.0 co-simulation FMUs, with a fixed-step master
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
  navigation_depth: 3
strict: true
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Tutorials:
      - First run: tutorials/first-run.md
      - Your own plant: tutorials/your-own-plant.md
      - Testing your system: tutorials/testing-your-system.md
  - How-to:
      - Other FMI tools: how-to/other-fmi-tools.md
      - Sweeps on a cluster: how-to/sweeps.md
      - Tuning the gains: how-to/tuning.md
      - Tuning the MIMO controller: how-to/mimo-tuning.md
  - Reference:
      - The cosim command: reference/cli.md
      - Experiment files and SSP: reference/experiment-files.md
      - The FMUs and their variables: reference/fmus.md
      - The plant models: reference/plants.md
      - Failure modes: reference/failure-modes.md
      - The Python API: reference/python-api.md
      - API from the docstrings: reference/api.md
      - API by room:
          - Shared small modules: reference/api-rooms/shared.md
          - cosim.fmus: reference/api-rooms/fmus.md
          - cosim.master: reference/api-rooms/master.md
          - cosim.systems: reference/api-rooms/systems.md
          - cosim.hosts: reference/api-rooms/hosts.md
          - cosim.analysis: reference/api-rooms/analysis.md
          - cosim.runs: reference/api-rooms/runs.md
          - cosim.sweeps: reference/api-rooms/sweeps.md
          - cosim.studies: reference/api-rooms/studies.md
          - cosim.testing: reference/api-rooms/testing.md
          - cosim.cli: reference/api-rooms/cli.md
  - Explanation:
      - The law and the experiments: explanation/law.md
      - Findings: explanation/findings.md
      - Design: explanation/design.md
      - Speed: explanation/speed.md
      - The FMI 3.0 layer: explanation/fmi3-layer.md
plugins:
  - search
  # a name on both the API page and its room's page: a link goes to the entry on its own page
  - autorefs:
      resolve_closest: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: public
            extensions:
              # the docstrings' Sphinx roles (:func:`x`, :class:`~a.b.C`) as links
              - scripts/sphinx_roles.py:
                  packages: [cosim, fmu_runtime, controller_fmu, plant_models]
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
