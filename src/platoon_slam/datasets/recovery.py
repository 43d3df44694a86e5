"""MCAP recordings cut short (a power loss mid-run: "File end magic is invalid"): read what the
file holds up to the damage, as `mcap recover` does, into a whole MCAP file beside it in the
cache, and say what was lost.

An MCAP file is written as a stream of records, its index (summary, footer) last, so a file cut
short has lost its index and the chunk it was writing: every whole chunk before that is kept.
The `mcap` library (Foxglove's, MIT) reads the stream record by record and writes the copy.
"""

from __future__ import annotations

import hashlib
import logging
import os
import struct
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

from ..errors import RecordingError

log = logging.getLogger(__name__)
MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Recovery:
    """What a cut-short recording kept."""

    bytes: int  # the damaged file's size
    bytes_read: int  # up to the end of its last whole record
    messages: int
    seconds_kept: float  # from the first kept message's log time to the last's
    damage: str  # what ended the reading

    def __str__(self) -> str:
        return (
            f"cut short ({self.damage}): read up to byte {self.bytes_read:,} of {self.bytes:,}; "
            f"{self.messages} messages, {self.seconds_kept:.1f} s of recording kept"
        )

    def as_dict(self) -> dict:
        return asdict(self)


def cut_short(path: Path) -> bool:
    """Whether ``path`` starts as an MCAP file but does not end as one."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
            f.seek(max(size - len(MAGIC), 0))
            tail = f.read(len(MAGIC))
    except OSError:
        return False
    return head == MAGIC and (size < 2 * len(MAGIC) or tail != MAGIC)


def cache_folder() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "platoon-slam" / "recovered"


def readable_copy(path: Path) -> tuple[Path, Optional[Recovery]]:
    """``path`` itself if it is whole, else its recovered copy (made once per damaged file, and
    reused: the mapper's reading process opens it too) and what was kept."""
    path = Path(path)
    if not cut_short(path):
        return path, None
    stat = path.stat()
    key = hashlib.sha256(f"{path.resolve()}:{stat.st_size}:{stat.st_mtime_ns}".encode()).hexdigest()[:16]
    copy = cache_folder() / f"{path.stem}-{key}.mcap"
    report = copy.with_suffix(".json")
    if copy.is_file() and report.is_file():
        import json

        try:
            return copy, Recovery(**json.loads(report.read_text()))
        except (OSError, ValueError, TypeError):  # a report of an older form: recover again
            pass
    kept = recover(path, copy)
    log.info("%s: %s; recovered copy %s", path, kept, copy)
    return copy, kept


def recover(source: Path, target: Path) -> Recovery:
    """Copy every whole record of ``source`` before its damage into a whole MCAP ``target``."""
    import json

    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    from ..formats import atomic

    target.parent.mkdir(parents=True, exist_ok=True)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    messages, first, last, read_to = 0, 0, 0, 0
    damage = "the file ends before its index"
    with open(source, "rb") as f, atomic.replacing(target) as tmp, open(tmp, "wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="platoon-slam recovery")
        records = StreamReader(f, emit_chunks=False).records
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    channels[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schemas.get(record.schema_id, 0), record.metadata
                    )
                elif isinstance(record, Message) and record.channel_id in channels:
                    writer.add_message(
                        channels[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence
                    )
                    messages, last = messages + 1, record.log_time
                    first = record.log_time if messages == 1 else first
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, record.metadata)
                read_to = f.tell()
        except (EndOfFile, struct.error):
            damage = "it ends part-way through a record"
        except Exception as err:  # whatever the damaged bytes make the reader raise
            damage = f"damaged record: {type(err).__name__}: {err}"
        writer.finish()
    if not messages:
        target.unlink(missing_ok=True)
        raise RecordingError(f"{source}: cut short before its first whole chunk ({damage}): no message can be read")
    kept = Recovery(source.stat().st_size, read_to, messages, (last - first) * 1e-9, damage)
    atomic.write_text(target.with_suffix(".json"), json.dumps(kept.as_dict()))
    return kept
