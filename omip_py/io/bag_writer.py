"""Writing ROS1 ``.bag`` files and ROS2 bag folders (mcap or sqlite3) message by message."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from omip_py.io import messages as m

if TYPE_CHECKING:
    from types import TracebackType

__all__ = ["BAG_FORMATS", "BagWriter"]

BAG_FORMATS = ("ros1", "mcap", "sqlite3")


class BagWriter:
    """A bag being written: topics are added on first use, messages are written as they come.

    Use as a context manager; on an exception the partial bag is left without its index
    (ROS1) or its metadata file (ROS2).

    Args:
        path: the ``.bag`` file (ros1) or the bag folder to create (mcap, sqlite3); must not exist.
        fmt: one of ``BAG_FORMATS``.
        compression: ``bz2`` or ``lz4`` chunks (ros1), ``zstd`` chunks (mcap) or messages
            (sqlite3); None for none.
    """

    def __init__(self, path: str | Path, fmt: str, compression: str | None = None) -> None:
        if fmt not in BAG_FORMATS:
            raise ValueError(f"bag format must be one of {BAG_FORMATS}, not {fmt!r}")
        allowed = ("bz2", "lz4") if fmt == "ros1" else ("zstd",)
        if compression is not None and compression not in allowed:
            raise ValueError(f"{fmt} bags compress with {' or '.join(allowed)}, "
                             f"not {compression!r}")
        self.path = Path(path)
        self.fmt = fmt
        self.ros1 = fmt == "ros1"
        self.store = m.typestore_for(self.ros1)
        self._connections: dict[str, Any] = {}
        if self.ros1:
            from rosbags.rosbag1 import Writer

            self._writer = Writer(self.path)
            if compression:
                self._writer.set_compression(Writer.CompressionFormat[compression.upper()])
        else:
            from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
            if compression:
                mode = CompressionMode.STORAGE if fmt == "mcap" else CompressionMode.MESSAGE
                self._writer.set_compression(mode, CompressionFormat.ZSTD)

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self._writer.close()
        else:
            self._writer.abort()

    def write(self, topic: str, msgtype: str, stamp: float, msg: Any) -> None:
        """Serialise ``msg`` of ``msgtype`` and write it on ``topic`` at time ``stamp`` (s)."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.store)
            self._connections[topic] = conn
        if self.ros1:
            data = self.store.serialize_ros1(msg, msgtype)
        else:
            data = self.store.serialize_cdr(msg, msgtype)
        self._writer.write(conn, int(round(stamp * 1e9)), data)
