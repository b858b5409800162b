"""The control process: the arm backend, the controller, the loop and its shared-memory I/O (no web stack, MCAP,
Foxglove or Zenoh: an import-linter contract says so)."""
