"""Live publishers of the console: the decimated feed and its Foxglove and Zenoh sinks (siblings that never
import each other)."""
