"""Exceptions raised by the converters package."""

from __future__ import annotations

__all__ = ["ConversionError"]


class ConversionError(Exception):
    """An input cannot be converted (missing, unreadable, or in an unknown layout)."""
