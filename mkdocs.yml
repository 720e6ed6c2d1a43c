site_name: nectar-async
site_description: An asyncio-native Python SDK that flies ArduPilot and PX4 multirotors.
repo_name: nectar-async
docs_dir: docs
strict: true
use_directory_urls: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.tabbed:
      alternate_style: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Yaw and heading: yaw.md
  - Firmware notes: firmware.md
  - Behaviour reference: behaviour.md
  - Transports & connection strings: transports.md
  - Simulator: simulator.md
  - PID tuning: pid-tuning.md
  - Multi-vehicle: multi-vehicle.md
  - Performance: performance.md
  - Sync facade: sync.md
  - Coming from MAVSDK, DroneKit, pymavlink: coming-from.md
  - Recording & tools: tools.md
  - Contributing to the docs: contributing-docs.md
  - API reference:
      - reference/index.md
      - nectar_async: reference/nectar_async.md
      - Types: reference/types.md
      - Errors: reference/errors.md
      - Frames: reference/frames.md
      - Telemetry topics: reference/telemetry.md
      - Vehicle: reference/vehicle.md
      - Navigation internals: reference/navigation.md
      - PID and setpoint configuration: reference/control.md
      - Geodesy: reference/geo.md
      - Transport contract: reference/transport.md
      - MAVLink transport: reference/mavlink.md
      - Simulator: reference/sim.md
      - Recording: reference/recording.md
      - Sync facade: reference/sync.md
      - Tools: reference/tools.md
