site_name: AUV STA co-simulation
site_description: FMI co-simulation of a super-twisting disturbance observer with PD/PID/backstepping control of an underwater vehicle
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - toc.follow
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
# each FMU's own documentation page becomes fmus/<model>.html (cosim/docs.py)
hooks:
  - cosim/docs.py
validation:
  links:
    not_found: warn
    anchors: warn
nav:
  - Home: index.md
  - Reproduce the paper:
      - Results beside the paper: paper.md
      - The observer: observer.md
      - The tank and fidelity: tank.md
      - The unknowns inferred: inference.md
  - Your vehicle: vehicle.md
  - Other FMI tools:
      - Tool by tool: other-tools.md
      - The FMU interface: fmu-interface.md
      - What the binary guarantees a host: shim.md
  - Real time and remote:
      - Real time and remote components: realtime.md
      - Scheduling and the live stream: live-stream.md
  - Faults and currents: faults.md
  - Campaigns and tuning: campaigns.md
  - Command line: command-line.md
  - Performance:
      - Performance: performance.md
      - The compiled models: performance-compiled.md
  - Development:
      - Tests and reference files: development.md
      - Mutation testing: mutation-testing.md
