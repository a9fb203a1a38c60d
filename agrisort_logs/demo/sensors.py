"""The demo robot's other sensors: aligned depth with CameraInfo, GNSS along a row map, and a row topic.

The demo's canopy is a plane seen side-on by a camera :data:`CAMERA_DISTANCE_M` away at zoom 1 (zooming
in is walking closer), with focal length ``FOCAL * width`` pixels; the leaves hang :data:`LEAVES_BEHIND_M`
behind the bunches. :func:`write_truth` (called by :func:`~agrisort_logs.demo.scene.render_demo`) keeps
what the sensors need beside the sequence (``truth/``: the camera poses, the berries' mask, every bunch's
true size); :class:`DemoSensors` turns it into the topics a vineyard robot records and writes the row map.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray
from pyproj import Transformer
from rosbags.typesys.store import Typestore

from converters.recording import SideTopic

if TYPE_CHECKING:
    from agrisort_logs.demo.spec import DemoSpec

__all__ = [
    "CAMERA_DISTANCE_M",
    "CAMERA_SIDE",
    "DEPTH_TOPIC",
    "GNSS_TOPIC",
    "INFO_TOPIC",
    "LEAVES_BEHIND_M",
    "ROW_ID",
    "ROW_TOPIC",
    "DemoSensors",
    "write_truth",
]

FOCAL = 0.9
"""fx = fy = FOCAL * image width, in pixels."""
CAMERA_DISTANCE_M = 1.0
"""From the camera to the bunches at zoom 1."""
LEAVES_BEHIND_M = 0.25
"""How far the leaves hang behind the bunches."""
ORIGIN = (46.0683, 11.1236)
"""Latitude, longitude of the row's start (a vineyard in Trentino); the row runs east."""
ROW_SPACING_M = 2.5
ROBOT_OFFSET_M = 1.0
"""The robot drives this far south of the row it films (driving east, its camera looks left, north)."""
CAMERA_SIDE = "left"
ROW_ID = "row-1"
NEXT_ROW = "row-2"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
INFO_TOPIC = "/camera/color/camera_info"
GNSS_TOPIC = "/gnss/fix"
ROW_TOPIC = "/row_id"
_FRAME_ID = "camera_color_optical_frame"


def write_truth(
    seq: Path,
    spec: DemoSpec,
    world: NDArray[np.float64],
    berries: NDArray[np.uint8],
    poses: list[tuple[float, float, float]],
) -> None:
    """Keep the camera poses, the berries' mask and the bunches' true sizes under ``seq/truth``."""
    truth = seq / "truth"
    truth.mkdir(parents=True, exist_ok=True)
    fx = FOCAL * spec.width
    metres_per_px = CAMERA_DISTANCE_M / fx  # on the bunches' plane, in canopy pixels
    cv2.imwrite(str(truth / "berries.png"), berries)
    np.savetxt(truth / "poses.txt", np.array(poses), delimiter=",", fmt="%.6f", header="cx,cy,zoom")
    rows = ["id,width_cm,height_cm,x_m"]
    for i, (x1, y1, x2, y2) in enumerate(world, start=1):
        rows.append(
            f"{i},{(x2 - x1) * metres_per_px * 100:.3f},{(y2 - y1) * metres_per_px * 100:.3f},"
            f"{(x1 + x2) / 2 * metres_per_px:.3f}"
        )
    (truth / "bunches.csv").write_text("\n".join(rows) + "\n")
    meta = {
        "width": spec.width,
        "height": spec.height,
        "fps": spec.fps,
        "fx": fx,
        "metres_per_px": metres_per_px,
        "row_length_m": berries.shape[1] * metres_per_px,
    }
    (truth / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")


class DemoSensors:
    """The demo row's depth, CameraInfo, GNSS and row topics, from ``seq/truth`` (see :func:`write_truth`).

    Args:
        seq: The rendered demo sequence.
        seed: Seed of the sensors' noise.
    """

    def __init__(self, seq: Path, seed: int = 11) -> None:
        truth = seq / "truth"
        self.meta: dict[str, Any] = json.loads((truth / "meta.json").read_text())
        self.poses = np.loadtxt(truth / "poses.txt", delimiter=",", ndmin=2)
        mask = cv2.imread(str(truth / "berries.png"), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise FileNotFoundError(f"{truth / 'berries.png'}: cannot read; delete {seq} to render it again")
        self.berries = mask
        self.seed = seed
        self._to_geo = Transformer.from_crs(
            f"+proj=aeqd +lat_0={ORIGIN[0]} +lon_0={ORIGIN[1]} +datum=WGS84 +units=m",
            "EPSG:4326",
            always_xy=True,
        )

    def bunch_sizes(self, seq: Path) -> NDArray[np.float64]:
        """(N, 2) every bunch's true width and height in cm, by MOT id - 1."""
        return np.loadtxt(seq / "truth" / "bunches.csv", delimiter=",", skiprows=1, ndmin=2)[:, 1:3]

    def _header(self, store: Typestore, version: int, stamp_ns: int) -> Any:
        t = store.types["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        if version == 1:
            return store.types["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=_FRAME_ID)
        return store.types["std_msgs/msg/Header"](stamp=t, frame_id=_FRAME_ID)

    def depth_mm(self, k: int) -> NDArray[np.uint16]:
        """Frame ``k``'s depth aligned to the colour image: millimetres, 0 where there is no return."""
        cx, cy, z = self.poses[k]
        w, h = int(self.meta["width"]), int(self.meta["height"])
        a = np.array([[z, 0, w / 2 - z * cx], [0, z, h / 2 - z * cy]])
        on_bunch = cv2.warpAffine(self.berries, a, (w, h), flags=cv2.INTER_NEAREST) > 0
        distance = CAMERA_DISTANCE_M / z
        metres = np.where(on_bunch, distance, distance + LEAVES_BEHIND_M)
        rng = np.random.default_rng(self.seed + k)
        # a smooth error of a few millimetres (a sensor's bias), and small holes where nothing came back
        bias = cv2.resize(
            rng.normal(0, 3.0, (h // 60 + 2, w // 60 + 2)), (w, h), interpolation=cv2.INTER_CUBIC
        )
        mm = np.round(metres * 1000 + bias)
        holes = cv2.resize(
            (rng.random((h // 8, w // 8)) < 0.03).astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST
        )
        mm[holes > 0] = 0  # no return
        out: NDArray[np.uint16] = mm.astype(np.uint16)
        return out

    def _depth(self, store: Typestore, version: int, k: int, stamp: int) -> object:
        mm = self.depth_mm(k)
        h, w = mm.shape
        return store.types["sensor_msgs/msg/Image"](
            header=self._header(store, version, stamp),
            height=h,
            width=w,
            encoding="16UC1",
            is_bigendian=0,
            step=2 * w,
            data=np.frombuffer(mm.astype("<u2").tobytes(), np.uint8),
        )

    def _info(self, store: Typestore, version: int, k: int, stamp: int) -> object | None:
        if k % 15:
            return None
        w, h, f = int(self.meta["width"]), int(self.meta["height"]), float(self.meta["fx"])
        t = store.types
        k_ = np.array([f, 0, w / 2, 0, f, h / 2, 0, 0, 1], np.float64)
        p = np.array([f, 0, w / 2, 0, 0, f, h / 2, 0, 0, 0, 1, 0], np.float64)
        roi = t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        fields: dict[str, Any] = {
            "header": self._header(store, version, stamp),
            "height": h,
            "width": w,
            "distortion_model": "plumb_bob",
            "binning_x": 0,
            "binning_y": 0,
            "roi": roi,
        }
        names = ("D", "K", "R", "P") if version == 1 else ("d", "k", "r", "p")
        for name, value in zip(names, (np.zeros(5), k_, np.eye(3).ravel(), p), strict=True):
            fields[name] = np.asarray(value, np.float64)
        return t["sensor_msgs/msg/CameraInfo"](**fields)

    def robot_xy(self, k: int) -> tuple[float, float]:
        """The robot's position at frame ``k`` in the row's local metres (x east along the row, y north)."""
        return float(self.poses[k, 0] * self.meta["metres_per_px"]), -ROBOT_OFFSET_M

    def _fix(self, store: Typestore, version: int, k: int, stamp: int) -> object | None:
        if k % 3:
            return None
        x, y = self.robot_xy(k)
        rng = np.random.default_rng(self.seed * 1000 + k)
        lon, lat = self._to_geo.transform(x + rng.normal(0, 0.05), y + rng.normal(0, 0.05))
        t = store.types
        status = t["sensor_msgs/msg/NavSatStatus"](status=2, service=1)
        return t["sensor_msgs/msg/NavSatFix"](
            header=self._header(store, version, stamp),
            status=status,
            latitude=float(lat),
            longitude=float(lon),
            altitude=210.0,
            position_covariance=np.diag([0.0025, 0.0025, 0.01]).ravel().astype(np.float64),
            position_covariance_type=2,
        )

    def _row(self, store: Typestore, version: int, k: int, stamp: int) -> object | None:
        return None if k % 15 else store.types["std_msgs/msg/String"](data=ROW_ID)

    def side_topics(self) -> list[SideTopic]:
        """The topics to record beside the images."""
        return [
            SideTopic(DEPTH_TOPIC, "sensor_msgs/msg/Image", self._depth),
            SideTopic(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", self._info),
            SideTopic(GNSS_TOPIC, "sensor_msgs/msg/NavSatFix", self._fix),
            SideTopic(ROW_TOPIC, "std_msgs/msg/String", self._row),
        ]

    def write_row_map(self, path: Path) -> Path:
        """Write the row map: the filmed row and the next one, as GeoJSON LineStrings in lon/lat."""
        length = float(self.meta["row_length_m"])
        features = []
        for row_id, y in ((ROW_ID, 0.0), (NEXT_ROW, ROW_SPACING_M)):
            coords = [list(self._to_geo.transform(x, y)) for x in np.linspace(0.0, length, 5)]
            features.append(
                {
                    "type": "Feature",
                    "properties": {"row_id": row_id},
                    "geometry": {"type": "LineString", "coordinates": coords},
                }
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"type": "FeatureCollection", "features": features}, indent=1) + "\n")
        return path
