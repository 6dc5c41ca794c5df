"""jaxvib's version: a leaf module, so any layer can read it without importing the package."""

__version__ = "0.7.1"
