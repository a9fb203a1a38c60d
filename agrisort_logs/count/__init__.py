"""The counting stage: each bunch counted once over a whole walk (offline stitching of tracklets)."""

from agrisort_logs.count.held import HeldFrame, HeldTracks
from agrisort_logs.count.stitching import stitch_rows

__all__ = ["HeldFrame", "HeldTracks", "stitch_rows"]
