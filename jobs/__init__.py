"""The job files shipped with doa (package data, found with importlib.resources; see doa.core.jobfiles)."""
