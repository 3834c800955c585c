site_name: daq
site_description: Drivers, simulators and data acquisition for wireless channel measurement campaigns with mobile robots
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

# Broken internal links and anchors fail `mkdocs build --strict`.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

exclude_docs: |
  *.py

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.tasklist
  - mkdocs-click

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
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true

nav:
  - Overview: index.md
  - Quick start: quickstart.md
  - Guide:
      - Simulated Pioneer: guide/simulated-pioneer.md
      - Connecting a real Pioneer: guide/real-pioneer.md
      - daq pioneer: guide/pioneer-cli.md
      - Calibration: guide/calibration.md
      - Antenna servo firmware: guide/servo-firmware.md
      - RSSI on a real robot: guide/rssi.md
      - Radio channel simulator: guide/channel-simulator.md
      - Campaign files: guide/campaigns.md
      - Runs and data: guide/runs.md
      - Simulated time: guide/simulated-time.md
      - Scale-out on Dask: guide/scale-out.md
      - Field setup and agents: guide/field-setup.md
      - Channel analysis: guide/channel-analysis.md
      - See-through mapping: guide/mapping.md
  - Hardware bring-up:
      - Pioneer 3-AT: bring-up/pioneer.md
      - Antenna servo: bring-up/servo.md
      - WLAN cards and monitor mode: bring-up/wlan.md
  - Troubleshooting: troubleshooting.md
  - File formats: formats.md
  - Reference:
      - Command line: reference/cli.md
      - Python API:
          - Core: reference/api/core.md
          - Transports: reference/api/transport.md
          - Protocols: reference/api/protocols.md
          - Devices: reference/api/devices.md
          - Simulators: reference/api/sim.md
          - Store: reference/api/store.md
          - Localisation: reference/api/localization.md
          - Campaigns: reference/api/campaign.md
          - Agents: reference/api/agent.md
          - Analysis: reference/api/analysis.md
          - Mapping: reference/api/mapping.md
          - Reports: reference/api/report.md
  - References: references.md
