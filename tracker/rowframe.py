"""The row frame: every frame's transform to the first frame's pixels, chained from the camera motion.

Stitching (:mod:`tracker.stitch`) and the row positions of the tables work in it; loop closures and the
global alignment (:mod:`tracker.posegraph`) keep it one consistent map.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracker.closures import Closure
from tracker.errors import InputError
from tracker.growing import with_room
from tracker.posegraph import Alignment, align_poses

__all__ = ["AnyFloats", "RowFrame", "float_boxes"]

FloatArray = NDArray[np.float64]
AnyFloats = NDArray[np.floating[Any]]  # float32 boxes too


_TO_ROW_CHUNK = 16384
"""Boxes placed at once by :meth:`RowFrame.to_row` (each box's 3x3 transform is gathered: 72 bytes a box)."""


def float_boxes(boxes: AnyFloats) -> AnyFloats:
    """Boxes as an (N, 4) float array.

    Float32 ones stay as they are (widened where they are used, a chunk at a time); others become float64.
    """
    b = np.asarray(boxes).reshape(-1, 4)
    return b if np.issubdtype(b.dtype, np.floating) else b.astype(np.float64)


class RowFrame:
    """Chains frame-to-frame camera motion into each frame's transform to the row frame (frame 0's pixels).

    Feed every frame's previous -> current 3x3 matrix in order with :meth:`add` (the first frame's is
    ignored: it has no previous frame), with the frame's image size where it is known, so that stitching
    can tell a box cut by the image border from a whole one.
    """

    def __init__(self) -> None:
        self._to_frame: FloatArray = np.eye(3)
        # every frame's transform to the row frame and its (width, height) (inf where unknown), in arrays
        # that grow by doubling: 88 bytes a frame, not a small array and a tuple per frame (about 300)
        self._n = 0
        self._poses: FloatArray = np.zeros((0, 3, 3))
        self._size_of: FloatArray = np.zeros((0, 2))

    def __len__(self) -> int:
        return self._n

    @property
    def _to_row(self) -> FloatArray:
        """The (N, 3, 3) transforms so far (a view)."""
        return self._poses[: self._n]

    @property
    def _sizes(self) -> FloatArray:
        """The (N, 2) image sizes so far (a view)."""
        return self._size_of[: self._n]

    def add(self, motion: FloatArray, image_size: tuple[int, int] | None = None) -> None:
        """Append the next frame's motion (previous frame's pixels -> this frame's).

        Args:
            motion: The 3x3 matrix.
            image_size: The frame's (width, height), where known.
        """
        m = np.asarray(motion, dtype=np.float64)
        if m.shape != (3, 3) or not np.all(np.isfinite(m)):
            raise InputError("motion must be a finite 3x3 matrix")
        n = self._n
        if n:
            self._to_frame = m @ self._to_frame
        try:
            inverse = np.asarray(np.linalg.inv(self._to_frame), dtype=np.float64)
        except np.linalg.LinAlgError:  # a degenerate estimate: keep the previous frame's transform
            inverse = self._poses[n - 1].copy() if n else np.eye(3)
            self._to_frame = np.asarray(np.linalg.inv(inverse), dtype=np.float64)
        self._poses = with_room(self._poses, n)
        self._size_of = with_room(self._size_of, n)
        self._poses[n] = inverse
        self._size_of[n] = (float(image_size[0]), float(image_size[1])) if image_size else (np.inf, np.inf)
        self._n = n + 1

    def align(self, closures: Sequence[Closure], linear_prior: float = 0.1) -> Alignment:
        """Align the walk with its loop closures (:func:`tracker.posegraph.align_poses`), in place.

        Every frame's transform to the row frame becomes the aligned one, so that stitching and the row
        positions see one consistent map. Call it once, after the last :meth:`add`.

        Args:
            closures: The walk's verified loop closures.
            linear_prior: How strongly the corrections keep each frame's scale and rotation
                (:func:`tracker.posegraph.align_poses`).

        Returns:
            What the alignment did (the closures used and dropped, its time).
        """
        result = align_poses(self._to_row, closures, self._sizes, linear_prior=linear_prior)
        self._poses = np.ascontiguousarray(result.poses, dtype=np.float64).reshape(-1, 3, 3)
        self._size_of = self._size_of[: self._n].copy()
        if self._n:
            self._to_frame = np.asarray(np.linalg.inv(self._poses[self._n - 1]), dtype=np.float64)
        return result

    def transforms(self) -> list[FloatArray]:
        """Every frame's 3x3 transform, its pixels -> the row frame (copies)."""
        return [m.copy() for m in self._to_row]

    def at_border(
        self, frame: int | NDArray[np.int64], boxes: AnyFloats, margin: float = 2.0
    ) -> NDArray[np.bool_]:
        """Whether each box [x1, y1, x2, y2] of its 0-based ``frame`` touches the image border (is cut)."""
        b = float_boxes(boxes)  # float32 as it is: its values compare exactly with float64 ones
        if not len(b):
            return np.zeros(0, bool)
        f = np.broadcast_to(np.asarray(frame, dtype=np.int64), (len(b),))
        size = self._sizes[f]
        m = np.float64(margin)  # compared in float64 whatever the boxes' type
        return (b[:, 0] <= m) | (b[:, 1] <= m) | (b[:, 2] >= size[:, 0] - m) | (b[:, 3] >= size[:, 1] - m)

    def to_row(self, frame: int | NDArray[np.int64], boxes: AnyFloats) -> FloatArray:
        """Boxes [x1, y1, x2, y2] of 0-based ``frame`` (one, or one per box) as row-frame [xc, yc, w, h]."""
        b = float_boxes(boxes)  # float32 boxes are widened a chunk at a time
        f = np.asarray(frame, dtype=np.int64)
        if f.ndim == 1 and len(b) > _TO_ROW_CHUNK:  # a whole walk's boxes: a chunk at a time
            parts = [
                self.to_row(f[i : i + _TO_ROW_CHUNK], b[i : i + _TO_ROW_CHUNK])
                for i in range(0, len(b), _TO_ROW_CHUNK)
            ]
            return np.concatenate(parts)
        b = np.asarray(b, dtype=np.float64)
        if f.ndim == 0:
            a = np.broadcast_to(self._to_row[int(f)], (len(b), 3, 3))
        else:
            a = self._to_row[f] if len(f) else np.zeros((0, 3, 3))
        centres = np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, np.ones(len(b))], axis=1)
        p = np.einsum("nij,nj->ni", a, centres)
        scale = np.sqrt(np.abs(np.linalg.det(a[:, :2, :2]))) if len(b) else np.zeros(0)
        return np.column_stack(
            [p[:, 0] / p[:, 2], p[:, 1] / p[:, 2], (b[:, 2] - b[:, 0]) * scale, (b[:, 3] - b[:, 1]) * scale]
        )
