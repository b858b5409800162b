"""Formats the processes share: the state as JSON, the MCAP recording format, the Foxglove schemas and the
files on disk (fixtures). Values and pure functions only; no process imports another through them."""
