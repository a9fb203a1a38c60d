"""Format conversions into and out of the layouts agrisort-logs reads."""

from converters.errors import ConversionError
from converters.images import IMAGE_SUFFIXES, images_to_mot

__all__ = ["IMAGE_SUFFIXES", "ConversionError", "images_to_mot"]
