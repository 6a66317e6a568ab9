"""slung's version (one place, read by the package face and by the environment record)."""

__version__ = "0.1.0"
