"""rosbag2 bags of the twin's topics: writing (crash-safe, split) and reading (with recovery).

Written with ``rosbags`` 0.11 (no ROS needed): bag format version 9, MCAP storage by default or
sqlite3 on request, the message definitions (from the pinned ``Stores.ROS2_KILTED`` typestore) and
the offered QoS profiles embedded, optional zstd (MCAP chunk compression / sqlite3 per message),
split by size or duration into ``<name>_<i>.mcap`` files of one bag folder, like ``ros2 bag record``.

Crash safety (what survives a SIGKILL): rosbags writes the MCAP summary and ``metadata.yaml`` only
on ``close()`` and keeps up to 1 MiB of messages in an in-memory chunk. :class:`BagWriter` closes
the pending chunk and flushes the file to the kernel every ``flush_period`` seconds (0.5 s by
default; sqlite3: a COMMIT), so that after a hard kill of the process the file holds every message
received up to at most ``flush_period`` (plus one write) before the kill. Such a bag has no summary,
no footer and no ``metadata.yaml``; :class:`BagReader` then reads the MCAP records one by one
(:func:`scan_mcap`: the ``mcap`` package's ``StreamReader``, stopping at the first incomplete record,
a chunk that fails its CRC-32 named and skipped) or reads the sqlite3 tables directly
(a ``.db3`` left with a ``-journal`` / ``-wal`` by a kill mid-transaction: from a temporary copy,
where sqlite can roll it back, the bag's own files only read), and :func:`repair_bag` rewrites
what was recovered into a clean bag. (``flush`` hands the bytes to the kernel: they survive the
death of the process; surviving a power cut would need ``fsync``, which ``fsync=True`` adds.)

A full or unwritable disk: the ``OSError`` becomes a :class:`~valvetrain_twin.errors.BagError`
naming the bag and the count of messages kept; the part already flushed stays readable.

These functions rely on two internals of rosbags 0.11 (pinned ``<0.12`` in setup.py):
``McapWriter.close_chunk()`` / ``.bio`` and ``Sqlite3Writer.conn``; ``test_record_bag.py`` covers them.
"""

from __future__ import annotations

import errno
import functools
import os
import shutil
import sqlite3
import struct
import tempfile
import time
import zlib
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

from ..contract import QOS, TOPIC_BY_NAME, TOPICS
from ..errors import BagError, InputError

STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = ("none", "zstd")
BAG_VERSION = 9
#: default folder of new recordings (relative to the working directory)
DEFAULT_BAG_ROOT = Path("bags")
_DISK_FULL = {errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", -1)}
_INFINITE = (9223372036, 854775807)  # rmw "infinite" duration as rosbag2 writes it


@functools.lru_cache(maxsize=1)
def typestore():
    """The pinned typestore (ROS 2 Kilted message definitions) used to serialise and describe."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_KILTED)


def contract_qos(key: str, depth: int | None = None):
    """rosbags ``Qos`` for a key of :data:`valvetrain_twin.contract.QOS` (the profile the twin offers)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    rel, dur, dep = QOS[key]
    inf = QosTime(*_INFINITE)
    return Qos(QosHistory.KEEP_LAST, int(depth if depth is not None else dep),
               QosReliability.RELIABLE if rel == "reliable" else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if dur == "transient_local" else QosDurability.VOLATILE,
               inf, inf, QosLiveliness.AUTOMATIC, inf, False)


def default_bag_path(root: str | os.PathLike | None = None, prefix: str = "") -> Path:
    """``bags/<prefix><YYYYmmdd_HHMMSS>`` (a free name: ``_2``, ``_3`` ... appended when taken)."""
    base = Path(root) if root is not None else DEFAULT_BAG_ROOT
    stem = prefix + datetime.now().strftime("%Y%m%d_%H%M%S")
    p = base / stem
    i = 2
    while p.exists():
        p = base / f"{stem}_{i}"
        i += 1
    return p


def _disk_error(exc: OSError, path: Path, what: str, kept: int, received: int | None = None) -> BagError:
    if exc.errno in _DISK_FULL:
        why = "the disk is full (or the file-size limit is reached)"
    elif exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        why = "the location is not writable"
    else:
        why = exc.strerror or str(exc)
    told = (f"{kept} of the {received} messages received are on disk and kept (the {received - kept} since the "
            f"last flush are lost)" if received is not None and received > kept else
            f"{kept} messages written before are kept")
    return BagError(f"cannot {what} bag {str(path)!r}: {why}; {told}",
                    "free space or choose another --out; read what was kept with `valvetrain-twin analyze`")


# ================================================================================== writing

@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list
    count: int = 0


def _write_chunk_crcs(st) -> None:
    """Make rosbags' MCAP writer ``st`` store each chunk's CRC-32 of its uncompressed records (it writes
    0, "not computed": 64 flipped bytes in a chunk were then read without a word). The chunk record is
    laid out by the MCAP spec (https://mcap.dev/spec#chunk-op0x06): opcode u8, length u64,
    message_start_time u64, message_end_time u64, uncompressed_size u64, uncompressed_crc u32, ...:
    the CRC sits 33 bytes after the record's start; it is written there once the record is out."""
    close_chunk = st.close_chunk

    def close_chunk_with_crc() -> None:
        crc = zlib.crc32(st.chunk.bio.getvalue())
        start = st.bio.tell()
        close_chunk()
        end = st.bio.tell()
        if end > start and crc:
            st.bio.seek(start + 33)
            st.bio.write(struct.pack("<I", crc))
            st.bio.seek(end)

    st.close_chunk = close_chunk_with_crc


class BagWriter:
    """Write the twin's topics to a rosbag2 bag (version 9), crash-safe and optionally split.

    Parameters
    ----------
    path:
        Bag folder to create (must not exist); ``None`` -> :func:`default_bag_path`.
    storage:
        ``"mcap"`` (default) or ``"sqlite3"``.
    compression:
        ``"none"`` or ``"zstd"`` (MCAP: zstd chunks, readable by any MCAP reader; sqlite3: per message).
    split_size:
        Start a new file when the current one reaches this many bytes (0: never).
    split_duration:
        Start a new file when the current one spans this many seconds of bag time (0: never).
    flush_period:
        Seconds between flushes of the pending chunk to the file (bounds the loss on a hard kill).
    fsync:
        Also ``fsync`` at each flush (survives power loss, costs I/O latency).
    custom_data:
        String key/values stored in ``metadata.yaml`` (``custom_data``).

    Use as a context manager, or call :meth:`open` / :meth:`close`. Messages are written with
    :meth:`write` (CDR bytes, e.g. from an rclpy ``raw=True`` subscription) or :meth:`write_msg`
    (a rosbags message object).
    """

    def __init__(self, path: str | os.PathLike | None = None, *, storage: str = "mcap",
                 compression: str = "none", split_size: int = 0, split_duration: float = 0.0,
                 flush_period: float = 0.5, fsync: bool = False, custom_data: dict | None = None):
        if storage not in STORAGES:
            raise InputError(f"bag storage {storage!r} is not supported", f"choose one of: {', '.join(STORAGES)}")
        if compression not in COMPRESSIONS:
            raise InputError(f"bag compression {compression!r} is not supported",
                             f"choose one of: {', '.join(COMPRESSIONS)}")
        if split_size < 0 or split_duration < 0 or flush_period <= 0:
            raise InputError("bag split size/duration must be >= 0 and the flush period > 0")
        self.path = Path(path) if path is not None else default_bag_path()
        self.storage = storage
        self.compression = compression
        self.split_size = int(split_size)
        self.split_duration_ns = int(split_duration * 1e9)
        self.flush_period = float(flush_period)
        self.fsync = fsync
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._topics: dict[str, _Topic] = {}
        self._conns: dict[str, Any] = {}
        self._writer = None
        self._split = -1
        self._split_start_ns: int | None = None
        self._files: list[dict] = []          # metadata of finished files
        self._last_flush = time.monotonic()
        self.message_count = 0
        #: messages in the files as far as the last successful flush or split close: what a failure keeps
        self.messages_on_disk = 0
        self.bytes_written = 0
        self.closed = False
        self._opened = False

    # ---------------------------------------------------------------- lifecycle
    def __enter__(self) -> "BagWriter":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    @property
    def stem(self) -> str:
        return self.path.name

    def _staging(self, i: int) -> Path:
        return self.path / f"{self.stem}_{i}"

    def _file_name(self, i: int) -> str:
        return f"{self.stem}_{i}.{'mcap' if self.storage == 'mcap' else 'db3'}"

    def open(self) -> "BagWriter":
        if self._opened:
            return self
        if self.path.exists():
            raise BagError(f"bag {str(self.path)!r} exists already", "choose another --out (bags are never overwritten)")
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise _disk_error(exc, self.path, "create", 0) from None
        self._opened = True
        self._start_split()
        return self

    def _start_split(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        self._split += 1
        w = Writer(self._staging(self._split), version=BAG_VERSION,
                   storage_plugin=StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3)
        if self.compression == "zstd":
            w.set_compression(CompressionMode.STORAGE if self.storage == "mcap" else CompressionMode.MESSAGE,
                              CompressionFormat.ZSTD)
        for k, v in self.custom_data.items():
            w.set_custom_data(k, v)
        try:
            w.open()
        except OSError as exc:
            raise _disk_error(exc, self.path, "create", self.message_count) from None
        if self.storage == "mcap":
            _write_chunk_crcs(w.storage)
        self._writer = w
        self._conns = {}
        self._split_start_ns = None
        for t in self._topics.values():
            self._connect(t)

    def _connect(self, t: _Topic) -> None:
        self._conns[t.name] = self._writer.add_connection(t.name, t.msgtype, typestore=typestore(),
                                                          offered_qos_profiles=t.qos)

    def add_topic(self, name: str, msgtype: str | None = None, qos: Sequence | str | None = None) -> None:
        """Declare a topic. ``msgtype`` defaults to the contract's type, ``qos`` (a list of rosbags
        ``Qos``, or a key of contract.QOS) to the contract's profile. Re-adding is a no-op."""
        if name in self._topics:
            return
        spec = TOPIC_BY_NAME.get(name.lstrip("/"))
        if msgtype is None:
            if spec is None:
                raise InputError(f"topic {name!r} is not in the twin's contract; give its message type")
            msgtype = spec.type
        if qos is None:
            qos = [contract_qos(spec.qos)] if spec is not None else []
        elif isinstance(qos, str):
            qos = [contract_qos(qos)]
        try:
            typestore().get_msgdef(msgtype)
        except Exception:  # noqa: BLE001 - rosbags raises TypesysError
            raise InputError(f"message type {msgtype!r} of topic {name!r} is unknown to the ROS 2 Kilted typestore") from None
        t = _Topic(name, msgtype, list(qos))
        self._topics[name] = t
        if self._writer is not None:
            self._connect(t)

    def add_contract_topics(self) -> None:
        """Declare every topic of the twin's contract with its contract QoS."""
        for t in TOPICS:
            self.add_topic(t.name)

    # ------------------------------------------------------------------- writing
    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialised (CDR) message received at ``timestamp_ns`` [ns since epoch]."""
        if self._writer is None:
            raise BagError(f"bag {str(self.path)!r} is not open")
        if topic not in self._topics:
            self.add_topic(topic)
        ts = int(timestamp_ns)
        if self._split_start_ns is None:
            self._split_start_ns = ts
        elif self.split_duration_ns and ts - self._split_start_ns >= self.split_duration_ns:
            self._rotate()
            self._split_start_ns = ts
        try:
            self._writer.write(self._conns[topic], ts, data)
        except OSError as exc:
            self._fail(exc)
        self._topics[topic].count += 1
        self.message_count += 1
        self.bytes_written += len(data)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()
        if self.split_size and self._file_size() >= self.split_size:
            self._rotate()

    def write_msg(self, topic: str, timestamp_ns: int, msg: Any, msgtype: str | None = None) -> None:
        """Serialise a rosbags message object (type of the topic) and :meth:`write` it."""
        if topic not in self._topics:
            self.add_topic(topic, msgtype)
        self.write(topic, timestamp_ns, typestore().serialize_cdr(msg, self._topics[topic].msgtype))

    def _file_size(self) -> int:
        st = self._writer.storage
        if self.storage == "mcap":
            return st.bio.tell() + st.chunk.bio.tell()
        try:
            return st.path.stat().st_size
        except OSError:
            return 0

    def flush(self) -> None:
        """Make every message written so far part of the file (survives a kill of this process)."""
        self._last_flush = time.monotonic()
        st = self._writer.storage if self._writer is not None else None
        if st is None:
            return
        try:
            if self.storage == "mcap":
                if st.chunk.bio.tell():
                    st.close_chunk()
                st.bio.flush()
                if self.fsync:
                    os.fsync(st.bio.fileno())
            else:
                st.conn.commit()
            self.messages_on_disk = self.message_count
        except OSError as exc:
            self._fail(exc)
        except sqlite3.OperationalError as exc:  # disk full in sqlite3
            self._fail(OSError(errno.ENOSPC, str(exc)) if "full" in str(exc) else OSError(errno.EIO, str(exc)))

    def maybe_flush(self) -> None:
        """:meth:`flush` when ``flush_period`` has passed since the last one (call from a timer)."""
        if self._writer is not None and time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def _fail(self, exc: OSError):
        """A write failed: keep what is on disk (already flushed chunks), drop the writer, raise BagError."""
        w, self._writer = self._writer, None
        if w is not None:
            try:
                w.abort()
            except Exception:  # noqa: BLE001 - disk is full: nothing more can be written
                pass
        self.closed = True
        raise _disk_error(exc, self.path, "write to", self.messages_on_disk, self.message_count) from None

    def _close_split(self) -> None:
        w, self._writer = self._writer, None
        if w is None:
            return
        staging = self._staging(self._split)
        try:
            w.close()
        except OSError as exc:
            self._writer = w
            self._fail(exc)
        import yaml

        meta = yaml.safe_load((staging / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        src = staging / meta["relative_file_paths"][0]
        name = self._file_name(self._split) + (".zstd" if src.name.endswith(".zstd") else "")
        src.replace(self.path / name)
        self.messages_on_disk = self.message_count
        shutil.rmtree(staging, ignore_errors=True)
        meta["relative_file_paths"] = [name]
        meta["files"][0]["path"] = name
        self._files.append(meta)

    def _rotate(self) -> None:
        self._close_split()
        self._start_split()

    def close(self, custom_data: dict | None = None) -> Path:
        """Close the current file (MCAP summary) and write ``metadata.yaml`` covering every file.

        ``custom_data``: more string key/values for ``metadata.yaml`` known only at the end (the
        recorder's per-topic counts of what it received, dropped and lost)."""
        if self.closed or not self._opened:
            return self.path
        self._close_split()
        self.closed = True
        self._write_metadata({str(k): str(v) for k, v in (custom_data or {}).items()})
        return self.path

    def _write_metadata(self, extra_custom: dict | None = None) -> None:
        import yaml

        files = [m for m in self._files if m["message_count"] or len(self._files) == 1]
        if not files:
            files = self._files[:1]
        for m in self._files:
            if m not in files:  # empty split file (rotation right before close)
                (self.path / m["relative_file_paths"][0]).unlink(missing_ok=True)
        starts = [m["starting_time"]["nanoseconds_since_epoch"] for m in files if m["message_count"]]
        ends = [m["starting_time"]["nanoseconds_since_epoch"] + m["duration"]["nanoseconds"]
                for m in files if m["message_count"]]
        start = min(starts) if starts else files[0]["starting_time"]["nanoseconds_since_epoch"]
        topics: dict[str, dict] = {}
        for m in files:
            for t in m["topics_with_message_count"]:
                name = t["topic_metadata"]["name"]
                if name in topics:
                    topics[name]["message_count"] += t["message_count"]
                else:
                    topics[name] = {"topic_metadata": dict(t["topic_metadata"]), "message_count": t["message_count"]}
        info = dict(files[0])
        info.update({
            "version": BAG_VERSION,
            "relative_file_paths": [m["relative_file_paths"][0] for m in files],
            "duration": {"nanoseconds": (max(ends) - start) if ends else 0},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(m["message_count"] for m in files),
            "topics_with_message_count": list(topics.values()),
            "files": [m["files"][0] for m in files],
        })
        if extra_custom:
            info["custom_data"] = {**(info.get("custom_data") or {}), **extra_custom}
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False), encoding="utf-8")
        tmp.replace(self.path / "metadata.yaml")

    @property
    def topic_counts(self) -> dict[str, int]:
        return {k: t.count for k, t in self._topics.items()}


# ================================================================================== reading

@dataclass
class TopicInfo:
    """One topic of a bag: name, type, message count, offered QoS (as stored) and definition."""

    name: str
    msgtype: str
    count: int
    qos: Any = None
    msgdef: str = ""
    msgdef_format: str = "ros2msg"


@dataclass
class _RecConn:
    id: int
    topic: str
    msgtype: str
    msgdef: str
    encoding: str
    qos: str


def _zstd_message(data: bytes) -> bytes:
    """One zstd-compressed sqlite3 message (rosbags' per-message mode), with the zstd module rosbags uses."""
    try:
        from compression import zstd  # type: ignore  # Python >= 3.14
    except ImportError:
        from backports import zstd  # type: ignore
    return zstd.decompress(data)


@dataclass
class McapScan:
    """Result of :func:`scan_mcap`: schemas, channels, messages (in file order) and how it ended."""

    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)   # id -> (name, encoding, data)
    channels: dict[int, _RecConn] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)      # (channel id, log_time, data)
    complete: bool = False          # footer found
    truncated_at: int | None = None  # byte offset of the first incomplete record
    #: chunks skipped as damaged: {"offset", "t_from_ns", "t_to_ns", "why"} ("fails its CRC", ...)
    bad_chunks: list[dict] = field(default_factory=list)


def _read_mcap(path: str | os.PathLike, messages: bool) -> McapScan:
    """Read an MCAP file's records in file order with the maintained ``mcap`` package's
    :class:`mcap.stream_reader.StreamReader` (no summary needed); ``messages=False`` only checks the
    chunks (decompressed and CRC-checked, their records not parsed). Stops at the footer, or at the
    first incomplete or corrupt record, whose byte offset is ``truncated_at``.

    Two things the reader does not do alone, wrapped here:

    * a damaged chunk must be named and skipped, the rest of the file read (issue 11). With
      ``emit_chunks=False`` the reader opens each chunk inside its ``records`` generator, and a CRC or
      decompression error raised there ends that generator for good (a Python generator that raised
      cannot be resumed). So the chunks are taken whole (``emit_chunks=True``) and opened here with the
      same library functions (``breakup_chunk`` / ``get_chunk_data_stream``, ``validate_crc=True``).
    * the byte offset of each record (for the damaged chunk's name and the cut's position): the reader
      reads the open file sequentially, so its position after each record is the next record's start.

    ``validate_crcs`` of the reader itself stays off: it would also CRC the whole data section, which
    rosbags writes as 0 (not computed), for nothing.
    """
    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, Chunk, Footer, Message, Schema
    from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk, get_chunk_data_stream

    out = McapScan()

    def take(r) -> None:
        if isinstance(r, Message):
            out.messages.append((r.channel_id, r.log_time, r.data))
        elif isinstance(r, Channel):
            name, _, msgdef = out.schemas.get(r.schema_id, ("", "", ""))
            out.channels[r.id] = _RecConn(r.id, r.topic, name, msgdef, r.message_encoding,
                                          r.metadata.get("offered_qos_profiles", ""))
        elif isinstance(r, Schema):
            out.schemas[r.id] = (r.name, r.encoding, bytes(r.data).decode("utf-8", "replace"))

    with open(path, "rb") as fh:
        records = StreamReader(fh, emit_chunks=True).records
        pos = 8   # the first record (the header) starts after the 8-byte magic
        while True:
            try:
                rec = next(records)
            except StopIteration:   # only after the footer, which ends the loop below first
                break
            except (McapError, struct.error, ValueError) as exc:
                # InvalidMagic, or fewer than 8 bytes: not an MCAP file. EndOfFile / struct.error: the
                # file ends inside a record (a cut); RecordLengthLimitExceeded, UnicodeDecodeError (a
                # ValueError): a corrupt record. Everything before it is kept.
                if isinstance(exc, InvalidMagic) or fh.tell() < 8:
                    raise BagError(f"{str(path)!r} is not an MCAP file (bad magic)") from exc
                out.truncated_at = pos
                break
            if isinstance(rec, Chunk):
                if rec.compression not in ("", "zstd", "lz4"):
                    raise BagError(f"MCAP chunk compression {rec.compression!r} is not supported")
                inner: list = []
                why = ""
                try:
                    if messages:
                        inner = breakup_chunk(rec, validate_crc=True)
                    elif rec.uncompressed_crc:   # 0: not computed by the writer, nothing to check
                        get_chunk_data_stream(rec, validate_crc=True)
                except CRCValidationError:
                    why = "fails its CRC"
                except Exception as exc:  # noqa: BLE001 - whatever zstd / lz4 / the record parser raise
                    why = f"is unreadable ({type(exc).__name__}: {exc})"
                if why:   # a damaged chunk: named and skipped, the records after it are still read
                    out.bad_chunks.append({"offset": pos, "t_from_ns": rec.message_start_time,
                                           "t_to_ns": rec.message_end_time, "why": why})
                for r in inner:
                    take(r)
            elif isinstance(rec, Footer):
                out.complete = True
                break
            elif messages:
                take(rec)
            pos = fh.tell()
    return out


def check_mcap_chunks(path: str | os.PathLike) -> list[dict]:
    """The damaged chunks of a complete MCAP file (each: offset, message time range, why), checked by
    their CRC-32 (chunks written with CRC 0, as rosbags' own writer does, cannot be checked). Reads
    the top-level records only; a file that ends early is :func:`scan_mcap`'s case, not this one's."""
    return _read_mcap(path, messages=False).bad_chunks


def _bad_chunk_line(name: str, b: dict) -> str:
    span = (f" (messages {b['t_from_ns'] * 1e-9:.3f}–{b['t_to_ns'] * 1e-9:.3f} s)" if b.get("t_to_ns") else "")
    return f"{name}: chunk at byte {b['offset']:,}{span} {b['why']}: its messages are skipped, the rest is read"


def scan_mcap(path: str | os.PathLike) -> McapScan:
    """Read an MCAP file record by record without its summary (a file cut by a crash or a copy).

    Stops cleanly at the first incomplete or corrupt record: everything before it is returned, and
    ``truncated_at`` is its byte offset; a chunk that fails its CRC-32 or does not decompress is named
    in ``bad_chunks`` and skipped, the records after it read. The records are read by the ``mcap``
    package's ``StreamReader`` (https://mcap.dev/spec; its chunk decompression and CRC check), see
    :func:`_read_mcap`.
    """
    return _read_mcap(path, messages=True)


class BagReader:
    """Read a bag of the twin's topics (MCAP or sqlite3, rosbag2 v1..9), also a killed or cut one.

    * A complete bag (``metadata.yaml`` present, files intact) is read with rosbags.
    * A bag without ``metadata.yaml`` (the recorder was killed), with an unfinished split, or whose
      file is truncated, is recovered: MCAP files are scanned record by record (:func:`scan_mcap`),
      sqlite3 files read table by table (with a ``-journal`` / ``-wal`` beside them, even with
      ``metadata.yaml``: from a temporary copy rolled back there). ``recovered`` is then True and
      ``warnings`` say what was lost.
    * Types come from the definitions embedded in the bag (so a bench's bag of other types is
      readable), else from the Kilted typestore. A message that cannot be decoded is skipped with a
      warning, not an exception.

    ``path`` may be the bag folder or one ``.mcap`` / ``.db3`` file.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.warnings: list[str] = []
        self.recovered = False
        self.topics: dict[str, TopicInfo] = {}
        self.storage = ""
        #: ``custom_data`` of ``metadata.yaml`` (e.g. the recorder's ``recorder_stats`` JSON); {} when absent
        self.custom_data: dict[str, str] = {}
        self._typestore = None
        self._reader = None   # rosbags Reader (complete bags)
        self._rec: list[tuple[str, str, int, bytes]] | None = None  # recovered (topic, type, t, data)
        self._open()

    # ---------------------------------------------------------------- open
    def _open(self) -> None:
        p = self.path
        if not p.exists():
            raise BagError(f"bag {str(p)!r} does not exist", "give a bag folder (with metadata.yaml) or an .mcap/.db3 file")
        if p.is_file():
            files = [p]
            folder = p.parent
        else:
            folder = p
            files = sorted(list(p.glob("*.mcap")) + list(p.glob("*.db3")) + list(p.glob("*/*.mcap"))
                           + list(p.glob("*/*.db3")), key=_file_order)
            if not files and not (p / "metadata.yaml").exists():
                raise BagError(f"{str(p)!r} holds no bag (no metadata.yaml, .mcap or .db3 file)",
                               "give the folder written by `valvetrain-twin record` or `ros2 bag record`")
        staging = [f for f in files if f.parent != folder]
        pending = [s.name for f in files if f.suffix == ".db3" for s in _sqlite_sidecars(f)
                   if not s.name.endswith("-shm") and s.stat().st_size > 0]
        if p.is_dir() and (p / "metadata.yaml").exists() and not staging and pending:
            # rosbags opens .db3 files immutable: it would ignore the journal / WAL and could
            # read pages of a transaction that never committed (or miss committed WAL frames)
            self.warnings.append(f"{', '.join(pending)} beside the bag (a write was interrupted): "
                                 "recovering from a temporary copy instead of the index")
        elif p.is_dir() and (p / "metadata.yaml").exists() and not staging and self._damaged(files):
            pass   # a chunk fails its CRC: recovered by scanning, the damaged chunks named and skipped
        elif p.is_dir() and (p / "metadata.yaml").exists() and not staging:
            try:
                self._open_rosbags(p)
                return
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - rosbags ReaderError & co: fall back to recovery
                self.warnings.append(f"bag index unreadable ({type(exc).__name__}: {exc}); recovering by scanning the files")
                self._close_rosbags()
        elif p.is_dir():
            self.warnings.append("bag has no metadata.yaml or an unfinished file (the recorder did not close it, "
                                 "e.g. it was killed): recovering by scanning the files")
        self._recover(files)

    def _damaged(self, files: list[Path]) -> bool:
        """Check the CRC of every chunk of the bag's MCAP files; warn about each damaged one."""
        found = False
        for f in files:
            if f.suffix != ".mcap":
                continue
            try:
                bad = check_mcap_chunks(f)
            except (OSError, BagError):
                continue   # the open that follows names it
            if bad:
                found = True
                self.warnings.append(f"{f.name}: {len(bad)} chunk(s) damaged (CRC): reading the file record by record")
        return found

    def _open_rosbags(self, p: Path) -> None:
        from rosbags.rosbag2 import Reader

        r = Reader(p)
        r.open()
        self._reader = r
        try:
            import yaml

            info = yaml.safe_load((p / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            self.custom_data = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        except Exception:  # noqa: BLE001 - custom data is informative only
            self.custom_data = {}
        self.storage = r.metadata.get("storage_identifier", "") if hasattr(r, "metadata") else ""
        conns = r.connections
        self._build_typestore([(c.msgtype, c.msgdef.data, "ros2idl" if c.msgdef.format.name == "IDL" else "ros2msg")
                               for c in conns if c.msgdef.format.name != "NONE"])
        for c in conns:
            qos = getattr(c.ext, "offered_qos_profiles", None)
            ti = self.topics.get(c.topic)
            if ti is None:
                self.topics[c.topic] = TopicInfo(c.topic, c.msgtype, c.msgcount, qos, c.msgdef.data,
                                                 c.msgdef.format.name.lower())
            else:
                ti.count += c.msgcount

    def _close_rosbags(self) -> None:
        if self._reader is not None:
            try:
                self._reader.close()
            except Exception:  # noqa: BLE001
                pass
        self._reader = None

    def _build_typestore(self, defs: Iterable[tuple[str, str, str]]) -> None:
        from rosbags.typesys import Stores, get_typestore, get_types_from_idl, get_types_from_msg

        ts = get_typestore(Stores.ROS2_KILTED)
        for msgtype, text, fmt in defs:
            if not text:
                continue
            try:
                if fmt == "ros2idl":
                    sep = "=" * 80 + "\n"
                    typs = {}
                    for part in (text.split(sep)[1:] if text.startswith(sep + "IDL: ") else [text]):
                        typs.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ") else part))
                else:
                    typs = get_types_from_msg(text, msgtype)
                known = {k: v for k, v in typs.items() if k not in ts.fielddefs}
                if known:
                    ts.register(known)
            except Exception as exc:  # noqa: BLE001 - a broken definition in a foreign bag
                self.warnings.append(f"type {msgtype!r}: embedded definition unreadable ({exc})")
        self._typestore = ts

    def _recover(self, files: list[Path]) -> None:
        self.recovered = True
        recs: list[tuple[str, str, int, bytes]] = []
        defs = []
        qos_by_topic: dict[str, str] = {}
        types: dict[str, str] = {}
        for f in files:
            if f.suffix == ".mcap":
                self.storage = "mcap"
                try:
                    sc = scan_mcap(f)
                except OSError as exc:
                    self.warnings.append(f"{f.name}: unreadable ({exc.strerror})")
                    continue
                except BagError as exc:
                    self.warnings.append(f"{f.name}: {exc}")
                    continue
                self.warnings.extend(_bad_chunk_line(f.name, b) for b in sc.bad_chunks)
                if not sc.complete:
                    self.warnings.append(f"{f.name}: no summary/footer, read up to byte {sc.truncated_at} "
                                         f"({len(sc.messages)} messages recovered)")
                for c in sc.channels.values():
                    defs.append((c.msgtype, c.msgdef, "ros2msg"))
                    types[c.topic] = c.msgtype
                    qos_by_topic[c.topic] = c.qos
                for cid, t, d in sc.messages:
                    c = sc.channels.get(cid)
                    if c is None:
                        continue
                    recs.append((c.topic, c.msgtype, t, d))
            elif f.suffix == ".db3":
                self.storage = "sqlite3"
                try:
                    recs.extend(self._recover_sqlite(f, defs, types, qos_by_topic))
                except sqlite3.DatabaseError as exc:
                    self.warnings.append(f"{f.name}: sqlite3 database unreadable ({exc})")
        recs.sort(key=lambda r: r[2])  # stable: file order kept for equal stamps
        self._rec = recs
        self._build_typestore(defs)
        counts: dict[str, int] = {}
        for r in recs:
            counts[r[0]] = counts.get(r[0], 0) + 1
        for topic, msgtype in types.items():
            self.topics[topic] = TopicInfo(topic, msgtype, counts.get(topic, 0), qos_by_topic.get(topic))
        if not files or (not recs and not types):
            raise BagError(f"bag {str(self.path)!r}: nothing could be recovered from {len(files)} file(s)"
                           + (f" ({'; '.join(self.warnings)})" if self.warnings else ""))

    def _recover_sqlite(self, f, defs, types, qos_by_topic):
        sidecars = _sqlite_sidecars(f)
        if not sidecars:  # nothing to roll back or replay: read the file in place, read-only
            con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
            try:
                return self._read_sqlite(con, defs, types, qos_by_topic)
            finally:
                con.close()
        # A -journal left by a kill mid-transaction is "hot": sqlite must roll it back before any
        # read, which a read-only connection cannot do ("attempt to write a readonly database"),
        # and a -wal holds committed frames not yet in the .db3. Copy the file and its sidecars to
        # a temporary folder and open the copy writable there: the user's files are never touched.
        names = ", ".join(s.name for s in sidecars)
        tmp = None
        try:
            tmp = Path(tempfile.mkdtemp(prefix="vt_bag_"))
            for src in (f, *sidecars):
                shutil.copyfile(src, tmp / src.name)
            con = sqlite3.connect(tmp / f.name)
            try:
                out = self._read_sqlite(con, defs, types, qos_by_topic)
            finally:
                con.close()
        except OSError as exc:
            raise sqlite3.DatabaseError(f"cannot copy it with its {names} to a temporary folder "
                                        f"({tmp or tempfile.gettempdir()}: {exc.strerror or exc}) to roll back "
                                        f"the interrupted write; free space there or set TMPDIR") from exc
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
        self.warnings.append(f"{f.name}: read from a temporary copy with its {names} "
                             f"(an interrupted write, rolled back there; the bag's files are unchanged): "
                             f"{len(out)} messages recovered")
        return out

    def _read_sqlite(self, con, defs, types, qos_by_topic):
        cols = [r[1] for r in con.execute("PRAGMA table_info(topics)")]
        rows = con.execute("SELECT * FROM topics").fetchall()
        topic_by_id = {}
        for row in rows:
            d = dict(zip(cols, row))
            topic_by_id[d["id"]] = (d["name"], d["type"])
            types[d["name"]] = d["type"]
            qos_by_topic[d["name"]] = d.get("offered_qos_profiles", "")
        try:
            for t, enc, text in con.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"):
                defs.append((t, text, enc))
        except sqlite3.DatabaseError:
            pass
        # zstd frame magic 28 b5 2f fd at the start of a message: CDR never starts like that
        first = con.execute("SELECT data FROM messages LIMIT 1").fetchone()
        comp = bool(first) and bytes(first[0][:4]) == b"\x28\xb5\x2f\xfd"
        out = []
        for tid, ts, data in con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
            name, typ = topic_by_id.get(tid, (None, None))
            if name is None:
                continue
            data = bytes(data)
            if comp:
                data = _zstd_message(data)
            out.append((name, typ, int(ts), data))
        return out

    # ------------------------------------------------------------------ access
    def close(self) -> None:
        self._close_rosbags()
        self._rec = None

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, msgtype, timestamp_ns, cdr_bytes)`` in time order."""
        want = None if topics is None else {t.lstrip("/") for t in topics} | set(topics)
        if self._reader is not None:
            conns = [c for c in self._reader.connections if want is None or c.topic in want]
            try:
                for c, t, d in self._reader.messages(connections=conns):
                    yield c.topic, c.msgtype, t, d
            except Exception as exc:  # noqa: BLE001 - file cut after the index was read
                self.warnings.append(f"reading stopped early: {type(exc).__name__}: {exc}")
            return
        for r in self._rec or ():
            if want is None or r[0] in want:
                yield r

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, Any]]:
        """``(topic, msgtype, timestamp_ns, message)`` in time order; a topic of a type with no
        definition is skipped, an undecodable message is skipped alone (the rest of its topic is
        still read), with one warning per topic and the count at the end."""
        bad: dict[str, int] = {}
        unknown: set[str] = set()
        ts = self._typestore
        for topic, msgtype, t, data in self.raw_messages(topics):
            if topic in unknown:
                continue
            if msgtype not in ts.fielddefs:
                unknown.add(topic)
                self.warnings.append(f"topic {topic!r}: type {msgtype!r} has no definition in the bag or the "
                                     f"ROS 2 typestore; topic skipped")
                continue
            try:
                msg = ts.deserialize_cdr(data, msgtype)
            except Exception as exc:  # noqa: BLE001 - corrupt payload
                if topic not in bad:
                    self.warnings.append(f"topic {topic!r}: a message of type {msgtype!r} cannot be decoded "
                                         f"({type(exc).__name__}: {exc}); undecodable messages are skipped")
                bad[topic] = bad.get(topic, 0) + 1
                continue
            yield topic, msgtype, t, msg
        for topic, n in bad.items():
            self.warnings.append(f"topic {topic!r}: {n} undecodable message{'s' if n > 1 else ''} skipped")


def _sqlite_sidecars(f: Path) -> list[Path]:
    """The ``-journal`` / ``-wal`` / ``-shm`` files sqlite keeps beside ``f`` (left by an interrupted write)."""
    return [s for s in (Path(f"{f}-journal"), Path(f"{f}-wal"), Path(f"{f}-shm")) if s.is_file()]


def _file_order(p: Path) -> tuple:
    stem = p.stem
    tail = stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, str(p))


def repair_bag(src: str | os.PathLike, dst: str | os.PathLike | None = None, **writer_kw) -> tuple[Path, BagReader]:
    """Rewrite what :class:`BagReader` can read of ``src`` (e.g. a bag cut by a kill) as a clean bag
    ``dst`` (default ``<src>_repaired``) with summary and metadata. Returns (dst, reader)."""
    reader = BagReader(src)
    out = Path(dst) if dst is not None else Path(str(Path(src).resolve()) + "_repaired")
    with BagWriter(out, storage=writer_kw.pop("storage", reader.storage or "mcap"), **writer_kw) as w:
        for ti in reader.topics.values():
            w.add_topic(ti.name, ti.msgtype, qos=[] if ti.name not in TOPIC_BY_NAME else None)
        for topic, _msgtype, t, data in reader.raw_messages():
            w.write(topic, t, data)
    return out, reader
