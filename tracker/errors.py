"""Exceptions raised by the tracker package."""

from __future__ import annotations

__all__ = ["ConfigError", "InputError", "TrackerError"]


class TrackerError(Exception):
    """Base class of every error the tracker raises."""


class ConfigError(TrackerError, ValueError):
    """A tracker or camera-motion option has an invalid value."""


class InputError(TrackerError, ValueError):
    """Detections, a frame or a motion matrix passed to the tracker has the wrong shape or type."""
