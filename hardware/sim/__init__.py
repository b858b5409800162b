"""The simulated WorkPartner / SimPartner arm: pinocchio dynamics behind ``hardware.Arm``."""
