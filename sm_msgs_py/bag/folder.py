"""A bag folder as ``ros2 bag record`` leaves it: its .mcap files (in metadata.yaml's order, or
by index) and its metadata.yaml."""
from __future__ import annotations

import os
import re
from pathlib import Path

from .errors import BagFormatError, BagNotFoundError

METADATA_FILE = "metadata.yaml"


METADATA_VERSION = 9  # rosbag2 in Jazzy


FILE_STEM = "run"     # <folder>/run_<index>.mcap


ROS_DISTRO = "jazzy"


def bag_files(path: str | os.PathLike) -> list[Path]:
    """The .mcap files of a bag: a .mcap file itself; for a folder, the files its metadata.yaml
    lists, or (no metadata.yaml, e.g. a recording that never closed) its ``*.mcap`` files in
    index order. FileNotFoundError when there is none."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise BagNotFoundError(f"bag {p} does not exist")
    meta = p / METADATA_FILE
    if meta.is_file():
        info = read_bag_metadata(p)
        files = [p / Path(f).name for f in info.get("relative_file_paths") or []]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagNotFoundError(f"bag {p}: {METADATA_FILE} lists missing file(s) {missing}")
        if files:
            return files
    files = sorted((f for f in p.glob("*.mcap") if f.is_file()), key=_file_index)
    if not files:
        raise BagNotFoundError(f"bag directory {p} holds no .mcap file")
    return files


def _file_index(path: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", path.stem)
    return (int(m.group(1)) if m else -1, path.name)


def read_bag_metadata(folder: str | os.PathLike) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a bag folder's metadata.yaml."""
    import yaml
    path = Path(folder) / METADATA_FILE
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh) or {}
    except FileNotFoundError:
        raise BagNotFoundError(f"{path}: no such file") from None
    except yaml.YAMLError as exc:
        raise BagFormatError(f"{path}: not YAML ({exc})") from None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagFormatError(f"{path}: no rosbag2_bagfile_information mapping")
    return info


def bag_file(path: str | os.PathLike) -> Path:
    """The first (for a one-file bag: the) .mcap file of a bag file or folder."""
    return bag_files(path)[0]


def repaired_path(path: str | os.PathLike) -> Path:
    """Where ``sm-bag repair`` writes by default: beside the input, in ``repaired/`` (a file
    ``run.mcap`` -> ``repaired/run.mcap``; a bag folder -> the bag folder ``<folder>/repaired/``,
    with its own metadata.yaml). A sub-folder, so the copy is never read as part of the bag."""
    src = Path(path)
    return src / "repaired" if src.is_dir() else src.parent / "repaired" / src.name
