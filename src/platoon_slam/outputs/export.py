"""`platoon-slam export DIR`: a map folder in the formats other tools open, beside the map.

- map.las / map.laz (ASPRS LAS 1.4, point format 0, millimetre scale; laspy + lazrs),
  map_ascii.ply (ASCII PLY, for tools without a binary reader);
- ROBOT.kitti (KITTI odometry: 3 x 4 row-major poses a line) with ROBOT.kitti.times (the
  recording's stamps in seconds, every nanosecond kept);
- floor.pgm + floor.yaml (ROS map_server occupancy grid) and map.bt (OctoMap binary tree),
  from mapping/occupancy.py;
- map.mcap: the map cloud (sensor_msgs/PointCloud2), each robot's path (nav_msgs/Path) and
  the floor plan (nav_msgs/OccupancyGrid), stamped at the run's start, and the map -> odometry
  transforms of poses.mcap (/tf), for Foxglove or Lichtblick: opened beside the recording, its
  scans fall into the map.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import stamps as timestamps
from .. import topics
from ..errors import PlatoonSlamError
from ..formats import atomic, manifest
from ..geometry import rotations
from ..formats import occupancy as occupancy_io
from ..formats.bag_writer import BagRecorder, T, header_ns, pose_msg

log = logging.getLogger(__name__)
LAS_SCALE = 0.001  # m per LAS integer unit


def write_las(path: Path | str, points: np.ndarray) -> Path:
    import laspy

    path = Path(path)
    las = laspy.create(point_format=0, file_version="1.4")
    las.header.scales = [LAS_SCALE] * 3
    las.header.offsets = np.floor(points.min(axis=0)) if len(points) else [0.0, 0.0, 0.0]
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    try:
        with atomic.replacing(path) as tmp:
            las.write(str(tmp))  # .laz compressed through lazrs
    except (OSError, laspy.errors.LaspyException) as err:
        raise PlatoonSlamError(f"{path}: cannot write LAS ({err})") from None
    return path


def write_ply_ascii(path: Path | str, points: np.ndarray) -> Path:
    path = Path(path)
    header_text = (
        f"ply\nformat ascii 1.0\ncomment platoon-slam map\nelement vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    rows = "\n".join(f"{x:.4f} {y:.4f} {z:.4f}" for x, y, z in points)
    atomic.write_text(path, header_text + rows + ("\n" if len(points) else ""))
    return path


def write_kitti(path: Path | str, stamps_ns: np.ndarray, poses: np.ndarray) -> tuple[Path, Path]:
    path = Path(path)
    times = path.with_name(path.name + ".times")
    with atomic.replacing(path) as tmp:
        np.savetxt(tmp, poses[:, :3, :4].reshape(len(poses), 12), fmt="%.9e")
    atomic.write_text(times, "".join(timestamps.to_text(ns) + "\n" for ns in stamps_ns))
    return path, times


def _cloud_msg(points: np.ndarray, ns: int):
    field: Any = T["sensor_msgs/msg/PointField"]
    data = np.ascontiguousarray(points, dtype="<f4")
    return T["sensor_msgs/msg/PointCloud2"](
        header=header_ns(ns, "map"),
        height=1,
        width=len(points),
        fields=[field(name=n, offset=4 * k, datatype=field.FLOAT32, count=1) for k, n in enumerate("xyz")],
        is_bigendian=False,
        point_step=12,
        row_step=12 * len(points),
        data=data.view(np.uint8).reshape(-1),
        is_dense=True,
    )


def _path_msg(stamps_ns: np.ndarray, poses: np.ndarray, ns: int):
    stamped = [
        T["geometry_msgs/msg/PoseStamped"](
            header=header_ns(s, "map"), pose=pose_msg(p[:3, 3], rotations.to_quaternion(p[:3, :3]))
        )
        for s, p in zip(stamps_ns, poses)
    ]
    return T["nav_msgs/msg/Path"](header=header_ns(ns, "map"), poses=stamped)


def _grid_msg(plan: np.ndarray, origin: np.ndarray, resolution: float, ns: int):
    info = T["nav_msgs/msg/MapMetaData"](
        map_load_time=header_ns(ns, "map").stamp,
        resolution=float(resolution),
        width=plan.shape[1],
        height=plan.shape[0],
        origin=pose_msg([origin[0], origin[1], 0.0], [0.0, 0.0, 0.0, 1.0]),
    )
    return T["nav_msgs/msg/OccupancyGrid"](
        header=header_ns(ns, "map"), info=info, data=plan.astype(np.int8).reshape(-1)
    )


def write_map_mcap(
    path: Path,
    cloud: np.ndarray,
    trajectories: dict,
    plan: np.ndarray,
    origin: np.ndarray,
    resolution: float,
    transforms: Sequence = (),
) -> Path:
    """``trajectories``: robot -> (stamps in nanoseconds, poses); ``transforms``: (ns,
    tf2_msgs/TFMessage) to write on /tf."""
    ns = min(int(s[0]) for s, _ in trajectories.values() if len(s))
    with BagRecorder(path, epoch=0.0) as rec:
        for stamp, message in transforms:
            rec.write_at(topics.TF, "tf2_msgs/msg/TFMessage", message, stamp)
        rec.write_at("/platoon_slam/map", "sensor_msgs/msg/PointCloud2", _cloud_msg(cloud, ns), ns)
        rec.write_at("/platoon_slam/floor", "nav_msgs/msg/OccupancyGrid", _grid_msg(plan, origin, resolution, ns), ns)
        for robot, (stamps, poses) in trajectories.items():
            rec.write_at(f"/platoon_slam/{robot}/path", "nav_msgs/msg/Path", _path_msg(stamps, poses, ns), ns)
    return path


def read_transforms(path: Path) -> list:
    """The (ns, TFMessage) messages on /tf of an MCAP file we wrote (none if it is not there)."""
    if not path.is_file():
        return []
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topics.TF]
        return [(stamp, reader.deserialize(raw, c.msgtype)) for c, stamp, raw in reader.messages(connections=conns)]


def write_export_outputs(map_dir: Path | str, voxel: float = 0.1) -> dict[str, Path]:
    """Every format above, from any map folder (outputs/map_folder.py); a 2D map's floor plan is its
    beams traced in the plane."""
    from ..mapping.occupancy import floor_plan, plane_plan, voxel_occupancy
    from .map_folder import read

    folder = read(map_dir)
    map_dir, cloud = folder.path, folder.cloud
    try:
        paths = {
            "las": write_las(map_dir / "map.las", cloud),
            "laz": write_las(map_dir / "map.laz", cloud),
            "ply_ascii": write_ply_ascii(map_dir / "map_ascii.ply", cloud),
        }
        for robot, (stamps, poses) in folder.trajectories.items():
            paths[f"{robot}_kitti"], paths[f"{robot}_kitti_times"] = write_kitti(
                map_dir / f"{robot}.kitti", stamps, poses
            )
    except OSError as err:
        raise PlatoonSlamError(f"{map_dir}: cannot write the exported files ({err.strerror})") from None
    grid = voxel_occupancy(cloud, folder.sensors, voxel)
    if folder.flat:
        plan, origin, cell = plane_plan(cloud, folder.sensors, voxel)
    else:
        (plan, origin), cell = floor_plan(grid, folder.floor, folder.band), grid.voxel
    paths["floor_pgm"], paths["floor_yaml"] = occupancy_io.write_map_server(map_dir / "floor", plan, origin, cell)
    paths["octomap"] = occupancy_io.write_octomap(
        map_dir / "map.bt", grid.centres(grid.occupied), grid.centres(grid.free), grid.voxel
    )
    paths["map_mcap"] = write_map_mcap(
        map_dir / "map.mcap", cloud, folder.trajectories, plan, origin, cell, read_transforms(map_dir / "poses.mcap")
    )
    log.info(
        "exported %s: %d free and %d occupied voxels of %.2f m",
        map_dir,
        grid.free.sum(),
        grid.occupied.sum(),
        grid.voxel,
    )
    manifest.add(map_dir, paths, "export")
    return paths
