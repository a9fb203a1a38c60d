"""agrisort-logs: offline AgriSORT tracking of grape bunches in field recordings."""

__version__ = "0.1.0"

__all__ = ["__version__"]
