"""A Kalman filter on [xc, yc, w, h] without velocity terms, vectorised over all tracks.

AgriSORT's objects are static; the camera moves. The prediction step therefore has no
transition model of its own: the camera's frame-to-frame transform carries each centre
into the new frame (and, optionally, scales the size), and the covariance is carried by
the transform's Jacobian and grows by the process noise Q. The measurement is the box
itself (H = I). Q and R are diagonal, sigma**2 * dt, as in the paper.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tracker.errors import InputError

__all__ = ["BoxKalmanFilter", "transform_centres"]

FloatArray = NDArray[np.float64]


def transform_centres(matrix: FloatArray, centres: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Map points through a 3x3 affine or projective transform.

    Args:
        matrix: 3x3 transform from the previous frame to the current one.
        centres: (N, 2) points in the previous frame.

    Returns:
        The (N, 2) mapped points and the (N, 2, 2) Jacobian of the mapping at each point.
    """
    n = centres.shape[0]
    x, y = centres[:, 0], centres[:, 1]
    a = matrix
    if a[2, 0] == 0.0 and a[2, 1] == 0.0 and a[2, 2] == 1.0:
        out = centres @ a[:2, :2].T + a[:2, 2]
        jac = np.broadcast_to(a[:2, :2], (n, 2, 2)).copy()
        return out, jac
    den = a[2, 0] * x + a[2, 1] * y + a[2, 2]
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)
    u = (a[0, 0] * x + a[0, 1] * y + a[0, 2]) / den
    v = (a[1, 0] * x + a[1, 1] * y + a[1, 2]) / den
    jac = np.empty((n, 2, 2))
    jac[:, 0, 0] = (a[0, 0] - u * a[2, 0]) / den
    jac[:, 0, 1] = (a[0, 1] - u * a[2, 1]) / den
    jac[:, 1, 0] = (a[1, 0] - v * a[2, 0]) / den
    jac[:, 1, 1] = (a[1, 1] - v * a[2, 1]) / den
    return np.stack([u, v], axis=1), jac


class BoxKalmanFilter:
    """Kalman filter state of every track, as arrays.

    ``x`` is (N, 4) [xc, yc, w, h] in pixels and ``p`` is (N, 4, 4). Rows are added with
    :meth:`add`, removed with :meth:`keep`, predicted all at once with :meth:`predict` and
    corrected for a subset with :meth:`update`.

    Args:
        sigma_q: Process noise standard deviation (the paper: 0.05).
        sigma_r: Measurement noise standard deviation (the paper: 0.00625).
    """

    def __init__(self, sigma_q: float = 0.05, sigma_r: float = 0.00625) -> None:
        if sigma_q <= 0 or sigma_r <= 0:
            raise InputError(f"noise values must be positive, got sigma_q={sigma_q}, sigma_r={sigma_r}")
        self.sigma_q = float(sigma_q)
        self.sigma_r = float(sigma_r)
        self.x: FloatArray = np.zeros((0, 4))
        self.p: FloatArray = np.zeros((0, 4, 4))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def q(self, dt: float) -> FloatArray:
        """Process noise Q = diag(sigma_q**2) * dt."""
        return np.eye(4) * (self.sigma_q**2 * dt)

    def r(self, dt: float) -> FloatArray:
        """Measurement noise R = diag(sigma_r**2) * dt."""
        return np.eye(4) * (self.sigma_r**2 * dt)

    def add(self, z: FloatArray, dt: float) -> None:
        """Start tracks at measurements ``z`` (M, 4), each with covariance R."""
        z = np.asarray(z, dtype=np.float64).reshape(-1, 4)
        self.x = np.concatenate([self.x, z])
        self.p = np.concatenate([self.p, np.broadcast_to(self.r(dt), (z.shape[0], 4, 4))])

    def keep(self, mask: NDArray[np.bool_]) -> None:
        """Keep only the rows where ``mask`` is true."""
        self.x = self.x[mask]
        self.p = self.p[mask]

    def predict(self, matrix: FloatArray, dt: float, scale_size: bool) -> None:
        """Carry every track into the current frame with the camera transform.

        Args:
            matrix: 3x3 transform from the previous frame to the current one.
            dt: Seconds since the previous frame.
            scale_size: Also scale w and h by the transform's local scale (the paper keeps them).
        """
        if len(self) == 0:
            return
        centres, jac = transform_centres(matrix, self.x[:, :2])
        j = np.zeros((len(self), 4, 4))
        j[:, :2, :2] = jac
        if scale_size:
            s = np.sqrt(np.abs(np.linalg.det(jac)))
            self.x[:, 2:] *= s[:, None]
            j[:, 2, 2] = s
            j[:, 3, 3] = s
        else:
            j[:, 2, 2] = 1.0
            j[:, 3, 3] = 1.0
        self.x[:, :2] = centres
        self.p = j @ self.p @ j.transpose(0, 2, 1) + self.q(dt)

    def update(self, idx: NDArray[np.intp], z: FloatArray, dt: float) -> None:
        """Correct tracks ``idx`` with measurements ``z`` (len(idx), 4); H is the identity."""
        if len(idx) == 0:
            return
        p = self.p[idx]
        s = p + self.r(dt)
        # K = P S^-1, with S and P symmetric: K^T = S^-1 P
        k = np.linalg.solve(s, p).transpose(0, 2, 1)
        innovation = np.asarray(z, dtype=np.float64) - self.x[idx]
        self.x[idx] = self.x[idx] + np.einsum("nij,nj->ni", k, innovation)
        self.p[idx] = p - k @ p
        self.x[idx, 2:] = np.maximum(self.x[idx, 2:], 1e-3)

    def shift(self, idx: NDArray[np.intp], offset: FloatArray) -> None:
        """Move the centres of tracks ``idx`` by ``offset`` (2,) pixels."""
        self.x[idx, :2] += offset
