"""The counting stage: each bunch counted once over a whole walk (offline stitching of tracklets)."""

from agrisort_logs.count.stitching import stitch_rows

__all__ = ["stitch_rows"]
