"""Offline commands (bring-up, calibration, experiments, retune): each uses the formats, the clients and the
``hardware.Arm`` seam, never a running console's internals."""
