"""What the demo renders: :class:`DemoSpec`."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DemoSpec"]


@dataclass(frozen=True)
class DemoSpec:
    """What to render.

    Attributes:
        name: Sequence name.
        frames: Number of frames.
        fps: Frame rate.
        width: Image width.
        height: Image height.
        bunches: Grape bunches along the row.
        seed: Random seed; the same spec always renders the same sequence.
    """

    name: str = "DemoRow"
    frames: int = 150
    fps: float = 15.0
    width: int = 960
    height: int = 540
    bunches: int = 24
    seed: int = 7
