"""Shared memory between the console's processes (iceoryx2): fixed-layout samples and their services."""
