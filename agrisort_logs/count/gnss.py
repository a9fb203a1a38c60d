"""The robot's GNSS track: its fixes, interpolated at the boxes' stamps."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DEFAULT_MAX_GAP_NS", "GnssTrack"]

DEFAULT_MAX_GAP_NS = 2_000_000_000
"""The longest gap between two fixes that :class:`GnssTrack` interpolates across (2 s)."""


class GnssTrack:
    """The robot's GNSS fixes, interpolated at other stamps.

    Fixes with ``status < 0`` (``NavSatStatus.STATUS_NO_FIX``) or a non-finite position are dropped; the
    rest are sorted by stamp (of fixes with the same stamp, the last given is kept).

    Args:
        stamps_ns: The fixes' stamps in nanoseconds.
        lat: Their latitudes in degrees.
        lon: Their longitudes in degrees.
        status: Their ``NavSatStatus`` status values, or ``None`` to keep all.
        max_gap_ns: The longest gap between two fixes interpolated across; beyond the first and the last
            fix, their position is held for up to half of it.

    Raises:
        ValueError: The arrays differ in length, or ``max_gap_ns`` is negative.
    """

    def __init__(
        self,
        stamps_ns: ArrayLike,
        lat: ArrayLike,
        lon: ArrayLike,
        status: ArrayLike | None = None,
        max_gap_ns: int = DEFAULT_MAX_GAP_NS,
    ) -> None:
        t = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        la = np.asarray(lat, dtype=np.float64).reshape(-1)
        lo = np.asarray(lon, dtype=np.float64).reshape(-1)
        st = None if status is None else np.asarray(status).reshape(-1)
        sizes = {len(t), len(la), len(lo)} | ({len(st)} if st is not None else set())
        if len(sizes) > 1:
            raise ValueError(f"GNSS arrays of different lengths ({len(t)}, {len(la)}, {len(lo)})")
        if max_gap_ns < 0:
            raise ValueError(f"max_gap_ns must be 0 or more, not {max_gap_ns}")
        keep = np.isfinite(la) & np.isfinite(lo) & (np.abs(la) <= 90) & (np.abs(lo) <= 180)
        if st is not None:
            keep &= st >= 0
        t, la, lo = t[keep], la[keep], lo[keep]
        order = np.argsort(t, kind="stable")
        t, la, lo = t[order], la[order], lo[order]
        last = np.ones(len(t), dtype=bool)  # the last fix of each stamp
        last[:-1] = t[1:] != t[:-1]
        self.stamps_ns: NDArray[np.int64] = t[last]
        """The kept fixes' stamps, sorted."""
        self.lat: NDArray[np.float64] = la[last]
        """The kept fixes' latitudes."""
        self.lon: NDArray[np.float64] = lo[last]
        """The kept fixes' longitudes."""
        self.max_gap_ns = int(max_gap_ns)
        # across the antimeridian the longitudes are interpolated unwrapped, then wrapped back
        self._lon_unwrapped = np.unwrap(self.lon, period=360.0) if len(self.lon) else self.lon

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def at(self, stamps_ns: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The robot's position at each stamp.

        Between two fixes at most ``max_gap_ns`` apart the position is interpolated linearly; at a fix it
        is that fix; before the first or after the last fix it is held for up to ``max_gap_ns / 2``.
        Anywhere else (a longer gap, far outside the fixes, no fixes) it is NaN.

        Args:
            stamps_ns: Stamps in nanoseconds.

        Returns:
            ``(lat, lon)`` in degrees, NaN where unknown.
        """
        q = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        lat = np.full(len(q), np.nan)
        lon = np.full(len(q), np.nan)
        ts, n = self.stamps_ns, len(self.stamps_ns)
        if n == 0 or len(q) == 0:
            return lat, lon
        right = np.searchsorted(ts, q, side="right")  # first fix after q
        left = right - 1  # last fix at or before q
        has_l, has_r = left >= 0, right < n
        li, ri = np.clip(left, 0, n - 1), np.clip(right, 0, n - 1)
        dl = (q - ts[li]).astype(np.float64)  # >= 0 where has_l
        dr = (ts[ri] - q).astype(np.float64)  # > 0 where has_r
        gap = dl + dr
        half = self.max_gap_ns / 2
        between = has_l & has_r & (gap <= self.max_gap_ns)
        hold_l = has_l & ~between & ((dl == 0) | (~has_r & (dl <= half)))
        hold_r = ~has_l & has_r & (dr <= half)
        w = np.where(between, dl / np.where(gap > 0, gap, 1.0), 0.0)
        lon_u = self._lon_unwrapped
        interp_lat = self.lat[li] * (1 - w) + self.lat[ri] * w
        interp_lon = lon_u[li] * (1 - w) + lon_u[ri] * w
        lat = np.where(between, interp_lat, lat)
        lon = np.where(between, interp_lon, lon)
        lat = np.where(hold_l, self.lat[li], np.where(hold_r, self.lat[ri], lat))
        lon = np.where(hold_l, lon_u[li], np.where(hold_r, lon_u[ri], lon))
        lon = np.where(np.abs(lon) > 180.0, (lon + 180.0) % 360.0 - 180.0, lon)  # NaN stays NaN
        return lat, lon
