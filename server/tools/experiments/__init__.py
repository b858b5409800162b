"""Headless demonstrations and experiments of the thesis (sections 4.2 and 4.4), on the simulated arm."""
