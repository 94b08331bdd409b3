"""Message sources of bags: rosbags' AnyReader, and a sequential scan of unindexed ROS1 bags.

A source lists its topics and yields deserialised messages in log-time order (file order for the
scan). An error met while reading stops the stream: the source is then marked incomplete and
the reason is kept in ``warnings``; the messages read up to there remain usable.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omip_py.errors import InputError

__all__ = ["TopicMeta", "BagSource", "open_bag_source"]


@dataclass
class TopicMeta:
    """One topic of a bag.

    Attributes:
        name: topic name.
        msgtype: ROS2-style message type, e.g. ``sensor_msgs/msg/Image``.
        count: number of messages (of the readable part for a scanned bag).
    """

    name: str
    msgtype: str
    count: int


class BagSource:
    """A readable bag: topics, time span, messages."""

    kind: str = "bag"

    def __init__(self) -> None:
        self.topics: dict[str, TopicMeta] = {}
        self.start_ns = 0
        self.end_ns = 0
        self.complete = True
        self.warnings: list[str] = []

    def messages(self, topics: set[str], start_ns: int | None = None
                 ) -> Iterator[tuple[str, int, Any]]:
        """Deserialised messages (topic, log time ns, message) of ``topics``."""
        raise NotImplementedError

    def first(self, topic: str, n: int = 1) -> list[Any]:
        """The first ``n`` readable messages of ``topic`` (fewer when the topic has fewer)."""
        out = []
        for _, _, msg in self.messages({topic}):
            out.append(msg)
            if len(out) >= n:
                break
        return out

    def close(self) -> None:
        """Release the file."""

    def _stop(self, path: Path, err: BaseException) -> None:
        """Mark the stream incomplete after an unreadable part."""
        if self.complete:
            self.complete = False
            self.warnings.append(
                f"{path}: the recording is truncated or corrupt after this point ({err}); "
                "the readable part before it is used"
            )


# Errors rosbags and sqlite raise on corrupt data while iterating.
def _read_errors() -> tuple[type[BaseException], ...]:
    import sqlite3

    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as R1Error
    from rosbags.rosbag2 import ReaderError as R2Error
    from rosbags.serde import SerdeError

    return (AnyReaderError, R1Error, R2Error, SerdeError, sqlite3.DatabaseError, struct.error,
            EOFError, OSError, KeyError, ValueError, IndexError, AssertionError)


class AnySource(BagSource):
    """A bag opened by ``rosbags.highlevel.AnyReader`` (ROS1 indexed, ROS2 mcap/sqlite3)."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        from rosbags.highlevel import AnyReader

        from omip_py.io.messages import typestore_for

        self.path = path
        self.kind = "ros1" if path.suffix == ".bag" else "ros2"
        self._reader = AnyReader([path], default_typestore=typestore_for(False))
        self._reader.open()
        try:
            self.start_ns = self._reader.start_time if self._reader.message_count else 0
            self.end_ns = self._reader.end_time if self._reader.message_count else 0
            for name, info in self._reader.topics.items():
                self.topics[name] = TopicMeta(name, info.msgtype or "", info.msgcount)
            self._conns: dict[str, list[Any]] = {}
            for conn in self._reader.connections:
                self._conns.setdefault(conn.topic, []).append(conn)
        except BaseException:
            self._reader.close()
            raise

    def messages(self, topics: set[str], start_ns: int | None = None
                 ) -> Iterator[tuple[str, int, Any]]:
        conns = [c for t in topics for c in self._conns.get(t, [])]
        if not conns:
            return
        errors = _read_errors()
        it = self._reader.messages(connections=conns, start=start_ns)
        while True:
            try:
                conn, t_ns, raw = next(it)
            except StopIteration:
                return
            except errors as err:
                self._stop(self.path, err)
                return
            try:
                msg = self._reader.deserialize(raw, conn.msgtype)
            except errors as err:
                self.warnings.append(f"{self.path}: skipped an undecodable message on "
                                     f"{conn.topic!r} ({err})")
                continue
            yield conn.topic, t_ns, msg

    def close(self) -> None:
        self._reader.close()


class Ros1ScanSource(BagSource):
    """A ROS1 bag without a usable index (recording killed, file cut short), read record by
    record up to its first unreadable byte."""

    kind = "ros1"

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__()
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.path = path
        self._conns: dict[int, tuple[str, str]] = {}
        self.store = get_typestore(Stores.EMPTY)
        counts: dict[str, int] = {}
        first = last = None
        for kind, payload in self._records(record_errors=False):
            if kind == "conn":
                cid, topic, msgtype, msgdef = payload
                if cid not in self._conns:
                    self._conns[cid] = (topic, msgtype)
                    try:
                        self.store.register(get_types_from_msg(msgdef, msgtype))
                    except Exception as err:  # noqa: BLE001 - any bad definition is reported
                        self.warnings.append(f"{path}: cannot parse the definition of "
                                             f"{msgtype!r} on {topic!r} ({err})")
            else:
                cid, t_ns, _ = payload
                if cid in self._conns:
                    topic = self._conns[cid][0]
                    counts[topic] = counts.get(topic, 0) + 1
                    first = t_ns if first is None else min(first, t_ns)
                    last = t_ns if last is None else max(last, t_ns)
        if self._scan_error is not None:
            self._stop(path, self._scan_error)
        else:
            self.complete = False
            self.warnings.append(f"{path}: {reason}; read without its index (was the recording "
                                 "interrupted?)")
        for topic, msgtype in self._conns.values():
            self.topics[topic] = TopicMeta(topic, msgtype, counts.get(topic, 0))
        self.start_ns, self.end_ns = first or 0, (last or 0) + 1

    def _records(self, record_errors: bool) -> Iterator[tuple[str, Any]]:
        """Connection and message records in file order; stops at the first unreadable one."""
        from rosbags.rosbag1.reader import Header, ReaderError, RecordType, decompressors

        self._scan_error = None
        errors = (ReaderError, struct.error, KeyError, ValueError, OSError, EOFError)
        with self.path.open("rb") as bio:
            bio.readline()
            try:
                Header.read(bio, RecordType.BAGHEADER)
                bio.seek(_read_u32(bio), os.SEEK_CUR)
                while True:
                    pos = bio.tell()
                    if not bio.read(1):
                        return
                    bio.seek(pos)
                    header = Header.read(bio)
                    op = header.get_uint8("op")
                    size = _read_u32(bio)
                    data = bio.read(size)
                    if op == RecordType.CHUNK:
                        compression = header.get_string("compression")
                        if len(data) < size and compression == "none":
                            # The chunk being recorded when the file ended: its complete
                            # messages are still readable.
                            yield from self._chunk_records(data, Header, RecordType, True)
                        if len(data) < size:
                            raise EOFError(f"chunk cut short: {len(data)} of {size} bytes")
                        decompress: Callable[[bytes], bytes] = decompressors[compression]
                        yield from self._chunk_records(decompress(data), Header, RecordType)
                    elif len(data) < size:
                        raise EOFError(f"record cut short: {len(data)} of {size} bytes")
                    elif op == RecordType.CONNECTION:
                        yield "conn", _connection(header, data, Header)
            except errors as err:
                self._scan_error = err
                return

    @staticmethod
    def _chunk_records(raw: bytes, Header: Any, RecordType: Any, partial: bool = False
                       ) -> Iterator[tuple[str, Any]]:
        from io import BytesIO

        bio = BytesIO(raw)
        while bio.tell() < len(raw):
            try:
                header = Header.read(bio)
                op = header.get_uint8("op")
                data = _read_exact(bio, _read_u32(bio))
            except Exception:
                if partial:  # the record the file ends in
                    return
                raise
            if op == RecordType.CONNECTION:
                yield "conn", _connection(header, data, Header)
            elif op == RecordType.MSGDATA:
                yield "msg", (header.get_uint32("conn"), header.get_time("time"), data)

    def messages(self, topics: set[str], start_ns: int | None = None
                 ) -> Iterator[tuple[str, int, Any]]:
        for kind, payload in self._records(record_errors=True):
            if kind != "msg":
                continue
            cid, t_ns, raw = payload
            topic, msgtype = self._conns.get(cid, ("", ""))
            if topic not in topics or (start_ns is not None and t_ns < start_ns):
                continue
            try:
                msg = self.store.deserialize_ros1(raw, msgtype)
            except Exception as err:  # noqa: BLE001 - corrupt payloads are skipped, reported
                self.warnings.append(f"{self.path}: skipped an undecodable message on "
                                     f"{topic!r} ({err})")
                continue
            yield topic, t_ns, msg


_MCAP_MAGIC = b"\x89MCAP0\r\n"


class McapScanSource(BagSource):
    """An MCAP file without its summary (recording killed, file cut short), read record by
    record up to its first unreadable byte; messages are decoded with the ROS2 typestore."""

    kind = "ros2"

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__()
        from omip_py.io.messages import typestore_for

        self.path = path
        self.store = typestore_for(False)
        self._channels: dict[int, tuple[str, str]] = {}
        counts: dict[str, int] = {}
        first = last = None
        for cid, t_ns, _ in self._scan():
            topic = self._channels[cid][0]
            counts[topic] = counts.get(topic, 0) + 1
            first = t_ns if first is None else min(first, t_ns)
            last = t_ns if last is None else max(last, t_ns)
        if self._scan_error is not None:
            self._stop(path, self._scan_error)
        else:
            self.complete = False
            self.warnings.append(f"{path}: {reason}; read without its summary (was the "
                                 "recording interrupted?)")
        for topic, msgtype in self._channels.values():
            self.topics[topic] = TopicMeta(topic, msgtype, counts.get(topic, 0))
        self.start_ns, self.end_ns = first or 0, (last or 0) + 1

    def _scan(self) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time ns, payload) of every message, in file order."""
        from io import BytesIO

        self._scan_error = None
        schemas: dict[int, str] = {}
        try:
            with self.path.open("rb") as bio:
                if bio.read(8) != _MCAP_MAGIC:
                    raise ValueError("not an MCAP file")
                yield from self._records(bio, schemas, BytesIO)
        except (ValueError, EOFError, struct.error, KeyError, OSError) as err:
            self._scan_error = err
        except Exception as err:  # noqa: BLE001 - decompression errors of a cut chunk
            self._scan_error = err

    def _records(self, bio: Any, schemas: dict[int, str], BytesIO: Any, partial: bool = False
                 ) -> Iterator[tuple[int, int, bytes]]:
        """Records of ``bio``; ``partial``: the data ends inside a record (the chunk the file
        was cut in), which ends the scan quietly."""
        from rosbags.rosbag2.storage_mcap import decompress

        while True:
            op = bio.read(1)
            if not op:
                return
            head = bio.read(8)
            (size,) = struct.unpack("<Q", head) if len(head) == 8 else (-1,)
            rec = bio.read(size) if size >= 0 else b""
            code = op[0]
            if size < 0 or len(rec) < size:
                if partial:
                    return
                if code == 0x06 and len(rec) > 40:
                    compression, at = _mcap_string(rec, 28)
                    if compression == "":
                        yield from self._records(BytesIO(rec[at + 8:]), schemas, BytesIO, True)
                raise EOFError(f"record cut short: {len(rec)} of {size} bytes")
            if code == 0x03:  # schema
                (sid,) = struct.unpack_from("<H", rec)
                name, _ = _mcap_string(rec, 2)
                schemas[sid] = name
            elif code == 0x04:  # channel
                cid, sid = struct.unpack_from("<HH", rec)
                topic, _ = _mcap_string(rec, 4)
                self._channels[cid] = (topic, schemas.get(sid, ""))
            elif code == 0x05:  # message
                cid, _, log_time, _ = struct.unpack_from("<HIQQ", rec)
                if cid in self._channels:
                    yield cid, log_time, rec[22:]
            elif code == 0x06:  # chunk
                _, _, raw_size, crc = struct.unpack_from("<QQQI", rec)
                compression, at = _mcap_string(rec, 28)
                (n,) = struct.unpack_from("<Q", rec, at)
                raw = decompress(rec[at + 8: at + 8 + n], compression, raw_size, crc)
                yield from self._records(BytesIO(raw), schemas, BytesIO)
            elif code == 0x0F:  # data end
                return

    def messages(self, topics: set[str], start_ns: int | None = None
                 ) -> Iterator[tuple[str, int, Any]]:
        for cid, t_ns, raw in self._scan():
            topic, msgtype = self._channels[cid]
            if topic not in topics or (start_ns is not None and t_ns < start_ns):
                continue
            try:
                msg = self.store.deserialize_cdr(raw, msgtype)
            except Exception as err:  # noqa: BLE001 - corrupt payloads are skipped, reported
                self.warnings.append(f"{self.path}: skipped an undecodable message on "
                                     f"{topic!r} ({err})")
                continue
            yield topic, t_ns, msg


def _mcap_string(rec: bytes, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", rec, at)
    return rec[at + 4: at + 4 + n].decode(), at + 4 + n


def _read_u32(bio: Any) -> int:
    return struct.unpack("<I", _read_exact(bio, 4))[0]


def _read_exact(bio: Any, size: int) -> bytes:
    data = bio.read(size)
    if len(data) != size:
        raise EOFError(f"record cut short: {len(data)} of {size} bytes")
    return data


def _connection(header: Any, data: bytes, Header: Any) -> tuple[int, str, str, str]:
    from io import BytesIO

    from rosbags.typesys.msg import normalize_msgtype

    inner = Header.read(BytesIO(struct.pack("<I", len(data)) + data))
    topic = header.get_string("topic")
    if not topic.startswith("/"):
        topic = "/" + topic
    return (header.get_uint32("conn"), topic, normalize_msgtype(inner.get_string("type")),
            inner.get_string("message_definition"))


def open_bag_source(path: Path) -> BagSource:
    """Open a ROS1 ``.bag``, a ROS2 bag folder, ``.mcap`` or ``.db3``.

    Raises:
        InputError: the file is not a readable bag (names the path and the reason).
    """
    from rosbags.highlevel import AnyReaderError

    note = None
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        files = sorted([*path.glob("*.mcap"), *path.glob("*.db3")])
        if len(files) != 1:
            raise InputError(f"{path}: a ROS2 bag folder needs metadata.yaml or exactly one "
                             f".mcap/.db3 file; found {len(files)}")
        note = f"{path}: no metadata.yaml (was the recording interrupted?); read {files[0].name}"
        path = files[0]
    if path.is_dir():
        files = sorted([*path.glob("*.mcap")])
        if len(files) == 1 and not _has_mcap_footer(files[0]):
            return _scan_mcap(files[0], "the file has no MCAP footer")
    try:
        source: BagSource = AnySource(path)
        if note:
            source.warnings.append(note)
        return source
    except (AnyReaderError, *_read_errors()) as err:
        if path.suffix == ".mcap" and _is_mcap(path):
            return _scan_mcap(path, str(err))
        if path.suffix == ".bag" and _is_ros1(path):
            try:
                source = Ros1ScanSource(path, str(err))
            except (OSError, EOFError, struct.error) as err2:
                raise InputError(f"{path}: unreadable ROS1 bag ({err2})") from err2
            if not source.topics:
                raise InputError(
                    f"{path}: no readable message in this ROS1 bag ({err})"
                ) from err
            return source
        if "malformed" in str(err):
            raise InputError(
                f"{path}: the sqlite3 database is damaged, e.g. cut short ({err}); sqlite3's "
                "'.recover' command may rescue its readable part"
            ) from err
        raise InputError(
            f"{path}: not a readable bag ({err}). Expected a ROS1 .bag, a ROS2 bag folder "
            "(with metadata.yaml), an .mcap or a .db3 file"
        ) from err


def _scan_mcap(path: Path, reason: str) -> BagSource:
    source = McapScanSource(path, reason)
    if not source.topics:
        raise InputError(f"{path}: no readable message in this MCAP file ({reason})")
    return source


def _is_mcap(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return f.read(8) == _MCAP_MAGIC
    except OSError:
        return False


def _has_mcap_footer(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 16:
                return False
            f.seek(-8, os.SEEK_END)
            return f.read(8) == _MCAP_MAGIC
    except OSError:
        return False


def _is_ros1(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return f.read(13) == b"#ROSBAG V2.0\n"
    except OSError:
        return False
