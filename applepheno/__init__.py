"""applepheno: phenotyping of individual apple trees with a multi-camera smartphone."""

__version__ = "0.1.0"
