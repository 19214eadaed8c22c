"""Convert bags between ROS 1 (.bag), ROS 2 sqlite3 and ROS 2 mcap (``locbench convert``).

``convert_bag(src, dst, fmt=None)``: rosbags does the work (``rosbags.convert``);
message definitions are converted to the destination's distribution (ROS 1
Noetic, ROS 2 Humble), so a converted bag reads back through the same topic
map to the same series. The format is ``fmt`` (ros1 | ros2 | mcap) or, when
None, inferred from ``dst``: a name ending in ``.bag`` is ROS 1, ``.mcap`` a
ROS 2 folder with mcap storage, anything else a ROS 2 sqlite3 folder.
(Estimated trajectories are exported as TUM by ``compare.io.tum.write_tum``.)
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

from compare.io.bags import FORMATS, _typestore, bag_format, bag_root
from compare.io.output_files import output_file
from fusion.errors import LogError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConvertResult:
    src: Path
    dst: Path
    src_format: str
    fmt: str
    topics: dict[str, int]  # topic -> message count written


def infer_format(dst: str | Path) -> str:
    name = Path(dst).name
    if name.endswith(".bag"):
        return "ros1"
    if name.endswith(".mcap"):
        return "mcap"
    return "ros2"


def convert_bag(src: str | Path, dst: str | Path, fmt: str | None = None, *,
                topics: list[str] | None = None) -> ConvertResult:
    """Convert the bag ``src`` to ``dst`` (which must not exist). topics: only these (default all)."""
    from rosbags.convert import ConverterError, convert
    from rosbags.highlevel import AnyReader

    src_root = bag_root(src)
    if not src_root.exists():
        raise LogError(f"{src_root}: no such bag")
    kind, storage = bag_format(src_root)
    fmt = fmt or infer_format(dst)
    if fmt not in FORMATS:
        raise LogError(f"unknown bag format {fmt!r}; formats: {', '.join(FORMATS)}")
    dst = Path(dst)
    if fmt == "ros1" and dst.suffix != ".bag":
        raise LogError(f"{dst}: a ROS 1 bag's name must end in .bag")
    if fmt != "ros1" and dst.suffix == ".bag":
        raise LogError(f"{dst}: a ROS 2 bag is a folder; its name must not end in .bag")
    if os.path.lexists(dst):
        raise LogError(f"{dst}: exists already, not overwriting")
    try:
        with AnyReader([src_root], default_typestore=_typestore(kind == "ros1")) as reader:
            available = {t: i.msgcount for t, i in reader.topics.items()}
    except Exception as exc:
        raise LogError(f"{src_root}: cannot read bag ({exc})") from exc
    if topics:
        missing = [t for t in topics if t not in available]
        if missing:
            raise LogError(f"{src_root}: no topic(s) {', '.join(missing)}; the bag has {', '.join(sorted(available))}")
    dst_ros1 = fmt == "ros1"
    same_family = (kind == "ros1") == dst_ros1
    try:
        with output_file(dst, replace=False) as staged:  # a cut-short conversion leaves no partial bag
            _convert(convert, src_root, staged, fmt, kind, same_family, dst_ros1, topics)
    except ConverterError as exc:
        raise LogError(f"{src_root} -> {dst}: cannot convert ({exc})") from exc
    except LogError:
        raise
    except Exception as exc:  # unexpected reader/writer errors, OSError
        raise LogError(f"{src_root} -> {dst}: cannot convert ({type(exc).__name__}: {exc})") from exc
    written = {t: n for t, n in available.items() if not topics or t in topics}
    logger.debug("converted %s (%s %s) to %s (%s)", src_root, kind, storage, dst, fmt)
    return ConvertResult(src_root, dst, f"{kind} ({storage})", fmt, written)


def _convert(convert, src_root: Path, dst: Path, fmt: str, kind: str, same_family: bool, dst_ros1: bool,
             topics: list[str] | None) -> None:
    """rosbags' convert of the bag src_root into dst (the staged path of the output)."""
    convert(srcs=[src_root], dst=dst, dst_storage="mcap" if fmt == "mcap" else "sqlite3", dst_version=9,
            compress=None, compress_mode="file", default_typestore=_typestore(kind == "ros1"),
            typestore=None if same_family else _typestore(dst_ros1), exclude_topics=[],
            include_topics=list(topics or []), exclude_msgtypes=[], include_msgtypes=[])
