"""rosbag2 directories with MCAP storage, written from serialized messages.

What ``ros2 bag record -s mcap`` would write: one ``<name>_0.mcap`` file (profile ``ros2``,
CDR messages, one ``ros2msg`` schema per type holding its complete message definition,
dependencies included, as rosbag2 and Foxglove expect) and ``metadata.yaml`` beside it, so
``ros2 bag info/play`` and Foxglove open the directory. Message definitions come from the
``.msg`` files of the installed interface packages (``share/<pkg>/msg``). Needs the ``mcap``
package; reading back (:func:`read_counts`, :func:`read_messages`) also ``mcap-ros2-support``.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import yaml

#: Primitive field types of the .msg format (no definition of their own).
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
               "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"}
_SEPARATOR = "=" * 80


def type_name(msg_type: type) -> str:
    """``geometry_msgs/msg/PoseStamped`` for the rclpy class of that message."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _msg_file(package: str, name: str) -> Path:
    """The .msg file: through the ament index of a sourced ROS install, else under this
    Python's prefix (the pip-installed ROS wheels of ``.venv``)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = Path(get_package_share_directory(package))
    except (OSError, PackageNotFoundError):
        share = Path(sys.prefix) / "share" / package
    return share / "msg" / f"{name}.msg"


def _field_types(text: str, package: str) -> list[str]:
    """The non-primitive field types of a .msg text, as ``pkg/msg/Name``."""
    out = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2 or "=" in tokens[1]:
            continue  # blank, or a constant (always of a primitive type)
        base = re.sub(r"<=\d+$", "", re.sub(r"\[.*\]$", "", tokens[0]))
        if base in _PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        pkg, _, name = base.rpartition("/")
        out.append(f"{pkg or package}/msg/{name}")
    return out


def message_definition(full_type: str) -> str:
    """The complete ``ros2msg`` definition of ``full_type`` (``pkg/msg/Name``): its own
    .msg text, then every type it uses, recursively, each after rosbag2's delimiter."""
    package, _, name = full_type.split("/")
    root = _msg_file(package, name).read_text(encoding="utf-8")
    parts, seen = [root.rstrip("\n")], {full_type}
    queue = _field_types(root, package)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dep_pkg, _, dep_name = dep.split("/")
        text = _msg_file(dep_pkg, dep_name).read_text(encoding="utf-8")
        parts.append(f"{_SEPARATOR}\nMSG: {dep}\n{text.rstrip(chr(10))}")
        queue += _field_types(text, dep_pkg)
    return "\n".join(parts) + "\n"


@dataclass
class _Topic:
    name: str
    type: str
    channel: int
    count: int = 0


class BagWriter:
    """Writes one rosbag2 directory (MCAP storage); refuses an existing path."""

    def __init__(self, directory: str | Path) -> None:
        from mcap.writer import CompressionType, Writer

        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=False)
        self.file = self.directory / f"{self.directory.name}_0.mcap"
        self._fh = open(self.file, "wb")
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="gaca_ros")
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._first: int | None = None
        self._last = 0
        self._closed = False

    def add_topic(self, name: str, msg_type: type) -> None:
        full = type_name(msg_type)
        if name in self._topics:
            return
        if full not in self._schemas:
            self._schemas[full] = self._writer.register_schema(
                name=full, encoding="ros2msg", data=message_definition(full).encode())
        channel = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[full],
            metadata={"offered_qos_profiles": ""})
        self._topics[name] = _Topic(name, full, channel)

    def write(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """One serialized (CDR) message of a registered topic, received at ``stamp_ns``."""
        entry = self._topics[topic]
        self._writer.add_message(channel_id=entry.channel, log_time=stamp_ns, data=data,
                                 publish_time=stamp_ns, sequence=entry.count)
        entry.count += 1
        self._first = stamp_ns if self._first is None else min(self._first, stamp_ns)
        self._last = max(self._last, stamp_ns)

    def close(self) -> None:
        """Finish the MCAP file (summary, index) and write ``metadata.yaml``."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._fh.close()
        start = self._first or 0
        duration = max(0, self._last - start)
        total = sum(t.count for t in self._topics.values())
        info = {"rosbag2_bagfile_information": {
            "version": 9, "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type,
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": [],
                                    "type_description_hash": ""},
                 "message_count": t.count} for t in self._topics.values()],
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.file.name],
            "files": [{"path": self.file.name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": {}, "ros_distro": "jazzy"}}
        (self.directory / "metadata.yaml").write_text(yaml.safe_dump(info, sort_keys=False),
                                                      encoding="utf-8")


def _bag_file(directory: str | Path) -> Path:
    meta = yaml.safe_load((Path(directory) / "metadata.yaml").read_text(encoding="utf-8"))
    info = meta["rosbag2_bagfile_information"]
    if info["storage_identifier"] != "mcap":
        raise ValueError(f"{directory}: storage {info['storage_identifier']!r}, not mcap")
    return Path(directory) / info["relative_file_paths"][0]


def read_counts(directory: str | Path) -> dict[str, int]:
    """Messages per topic, from the MCAP file's own summary (as ``ros2 bag info`` shows)."""
    from mcap.reader import make_reader

    with open(_bag_file(directory), "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    return {summary.channels[cid].topic: n for cid, n in counts.items()}


def read_messages(directory: str | Path, topics: list[str] | None = None,
                  ) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, type, log time ns, decoded message) for every message, decoded from the
    bag's own message definitions (not this machine's), as Foxglove decodes them."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(_bag_file(directory), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
            yield channel.topic, schema.name if schema else "", message.log_time, decoded
