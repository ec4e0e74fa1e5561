"""The one version of the corridor-nmpc distribution, read by its three packages and by pyproject.toml."""

__version__ = "1.0.0"
