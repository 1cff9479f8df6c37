"""What the paths given to an ingest hold: ROS 1 bags, ROS 2 bags (MCAP or sqlite3 files or
folders), CSV exports, or folders of them."""

from __future__ import annotations

import re
from pathlib import Path

from vinebench.data import csv_export
from vinebench.data.bagio import ROS2_SUFFIXES, is_ros2_folder
from vinebench.data.naming import recording_name
from vinebench.data.sources import BagSource
from vinebench.errors import DataError


def _is_csv_tempo(path: Path) -> bool:
    return path.is_dir() and (path / "gps.csv").is_file() and (path / "pointcloud").is_dir()


def _is_csv_blt(path: Path) -> bool:
    return path.is_dir() and (path / "robot0").is_dir() and (
        (path / "robot0" / "gps0").is_dir() or (path / "robot0" / "lidar_3d").is_dir())


def source_of(path: Path):
    """The source a path is itself, or None when it is a folder to look inside."""
    if path.is_file():
        if path.suffix == ".bag":
            return BagSource([path])
        if path.suffix in ROS2_SUFFIXES:
            if is_ros2_folder(path.parent):
                return BagSource([path.parent])
            return BagSource([path])
        return None
    if is_ros2_folder(path):
        return BagSource([path])
    if _is_csv_tempo(path):
        return csv_export.TempoCsvRun(path)
    if _is_csv_blt(path):
        return csv_export.BltCsvRecording(path)
    if path.name == "robot0" and _is_csv_blt(path.parent):
        return csv_export.BltCsvRecording(path.parent)
    return None


def discover(paths: list[Path]) -> tuple[list, list[tuple[str, str]]]:
    """Sources under the given paths (each a bag, a bag folder, a CSV export or a folder holding
    them), plus (path, problem) for inputs that are none of these. ROS 1 bags of one recording
    split into name_0.bag, name_1.bag, ... become one source."""
    found: list = []
    problems: list[tuple[str, str]] = []
    seen: set[Path] = set()

    def add(src) -> None:
        key = src.target.resolve()
        if key not in seen:
            seen.add(key)
            found.append(src)

    def walk(folder: Path) -> int:
        n = 0
        for child in sorted(folder.iterdir()):
            src = source_of(child)
            if src is not None:
                add(src)
                n += 1
            elif child.is_dir():
                n += walk(child)
        return n

    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise DataError(f"input {path} does not exist: check the path")
        src = source_of(path)
        if src is not None:
            add(src)
        elif path.is_dir():
            if walk(path) == 0:
                problems.append((str(path), "holds no ROS bag (.bag, .mcap, .db3, a ROS 2 bag "
                                            "folder) and no CSV export (gps.csv + pointcloud/, or "
                                            "robot0/gps0 + robot0/lidar_3d)"))
        else:
            problems.append((str(path), "is not a ROS bag (.bag, .mcap, .db3) nor a CSV export "
                                        "folder"))
    # Join split ROS 1 bags: same folder, same recording name.
    groups: dict[tuple[Path, str], list[BagSource]] = {}
    out: list = []
    for src in found:
        if isinstance(src, BagSource) and src.bag.ros1:
            key = (src.target.parent.resolve(), recording_name(src.target))
            if key in groups:
                groups[key].append(src)
                continue
            groups[key] = [src]
        out.append(src)
    merged = []
    for src in out:
        if isinstance(src, BagSource) and src.bag.ros1:
            group = groups[(src.target.parent.resolve(), recording_name(src.target))]
            if len(group) > 1:
                paths_ = sorted((s.target for s in group), key=_split_index)
                src = BagSource(paths_)
        merged.append(src)
    return merged, problems


def _split_index(path: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", path.stem)
    return (int(m.group(1)) if m else -1, path.name)
