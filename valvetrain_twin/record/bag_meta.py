"""Details of a closed bag that ``ros2 bag info`` and other tools show (no ROS imports).

* :func:`ros_distro` — the ROS 2 distribution the twin runs on: ``$ROS_DISTRO`` (set by a sourced ROS
  install), else ``kilted`` when rclpy comes from the PyPI ``ros-rclpy`` wheel (the ``[ros]`` extra
  installs the ROS 2 Kilted builds, see setup.py), else ``unknown``. rosbags itself writes
  ``ros_distro: rosbags`` into ``metadata.yaml``, which names the writer library, not a distribution.
* :func:`set_ros_distro` — put that name into a closed bag's ``metadata.yaml`` (atomic replace).
* :func:`relocate_paths` — rewrite a copy of a bag with the developer's absolute paths in its JSON
  string messages (``valvetrain/derived`` ``config_file``, ``valvetrain/monitor_params``
  ``omega_source``) cut to the file name, as done for the shipped ``bags/sample_demo``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Sequence

#: ROS 2 distribution of the ros-* PyPI wheels pinned in constraints.txt
WHEEL_DISTRO = "kilted"


def ros_distro() -> str:
    """Name of the ROS 2 distribution in use (see module docstring)."""
    env = os.environ.get("ROS_DISTRO", "").strip()
    if env:
        return env
    try:
        from importlib.metadata import PackageNotFoundError, distribution

        try:
            distribution("ros-rclpy")
            return WHEEL_DISTRO
        except PackageNotFoundError:
            return "unknown"
    except Exception:  # noqa: BLE001 - metadata machinery unavailable
        return "unknown"


def set_ros_distro(bag: str | Path, distro: str | None = None) -> str:
    """Set ``ros_distro`` in ``bag/metadata.yaml`` (a closed bag); returns the name written."""
    import yaml

    meta = Path(bag) / "metadata.yaml"
    data = yaml.safe_load(meta.read_text(encoding="utf-8"))
    name = distro or ros_distro()
    data["rosbag2_bagfile_information"]["ros_distro"] = name
    tmp = meta.with_name("metadata.yaml.tmp")
    tmp.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    tmp.replace(meta)
    return name


#: absolute paths of a developer's machine (what a shipped file must not hold)
ABSOLUTE = re.compile(r"(?:/work|/home|/root|/Users|/tmp)/[^\s\"':,]*/([^/\s\"':,]+)")


def relocate_paths(src: str | Path, dst: str | Path, distro: str | None = None) -> int:
    """Copy bag ``src`` to ``dst`` (must not exist) with absolute paths in ``std_msgs/String`` messages
    replaced by their file name; every other message is copied byte for byte, with its topic's type,
    definition and offered QoS. Returns the number of messages changed."""
    from .bag import BagReader, BagWriter, typestore

    ts = typestore()
    reader = BagReader(src)
    changed = 0
    custom = {k: ABSOLUTE.sub(lambda m: m.group(1), v) for k, v in (reader.custom_data or {}).items()}
    with BagWriter(dst, storage=reader.storage or "mcap", compression="zstd", custom_data=custom) as w:
        for name, info in reader.topics.items():
            w.add_topic(name, msgtype=info.msgtype, qos=list(info.qos) or None)
        for topic, msgtype, t_ns, raw in reader.raw_messages():
            if msgtype == "std_msgs/msg/String":
                msg = ts.deserialize_cdr(raw, msgtype)
                new = ABSOLUTE.sub(lambda m: m.group(1), msg.data)
                if new != msg.data:
                    raw = ts.serialize_cdr(type(msg)(data=new), msgtype)
                    changed += 1
            w.write(topic, t_ns, raw)
    set_ros_distro(dst, distro)
    return changed


def replay_plan(counts: dict[str, int], published: Sequence[str], skipped: dict[str, str]) -> str:
    """The line ``replay`` prints before publishing: how many of the bag's messages it will publish and,
    when that is fewer than the bag holds, which topics it leaves out and why.

    ``counts``: topic -> messages in the bag; ``published``: the topics it publishes; ``skipped``:
    topic -> reason (e.g. "not in --topics", "type ... not importable")."""
    total = sum(counts.values())
    n = sum(counts.get(t, 0) for t in published)
    line = f"{n} of the bag's {total} messages on {len(published)} of {len(counts)} topics"
    if n < total:
        left = [f"{t} ({counts.get(t, 0)}: {why})" for t, why in sorted(skipped.items())]
        line += "; not published: " + ", ".join(left)
    return line


def replay_done(published: int, planned: int, reached_end: bool = True) -> str:
    """The closing line of ``replay``: the count, and why it differs from the plan if it does."""
    line = f"done: {published} of {planned} planned messages published"
    if published < planned:
        why = ("the bag's end came first: the files hold fewer readable messages than its metadata counts"
               if reached_end else "the replay was stopped before the bag's end")
        line += f" ({planned - published} not sent: {why})"
    return line
