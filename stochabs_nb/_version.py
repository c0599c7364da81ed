"""The package version (kept apart so that every layer can read it without importing the package root)."""

__version__ = "0.1.0"
