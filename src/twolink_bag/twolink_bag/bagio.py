"""rosbag2 bags without rosbag2: writing (rosbags, MCAP, metadata v9), splitting, reading
into numpy arrays, and recovering a bag whose writer was killed.

No rclpy here: the recorder node wraps :class:`BagWriter`; the analysis uses
:func:`read_bag`; ``twolink bag recover`` uses :func:`recover`.
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from collections.abc import Iterable
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
import shutil
import struct
from typing import Any

from rosbags.interfaces import Qos
from rosbags.interfaces import QosDurability
from rosbags.interfaces import QosHistory
from rosbags.interfaces import QosLiveliness
from rosbags.interfaces import QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.serde import SerdeError
from rosbags.typesys import Stores
from rosbags.typesys import get_typestore

from twolink_core.wire import cdr
from twolink_core.wire.cdr import CdrError
from twolink_core.wire.recording import COMPRESSIONS

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: the end of a message's last field, for the loop's variable-length types (rosbags'
#: generic size function took 6 us a JointState, an eighth of a recorded lockstep step)
_MESSAGE_END = {'sensor_msgs/msg/JointState': cdr.joint_state_end,
                'std_msgs/msg/Float64MultiArray': cdr.float64_multiarray_end}
BAG_VERSION = 9


class BagError(Exception):
    """A bag cannot be read, written or recovered; the text says why in one line."""


def minimal_cdr(data: bytes, msgtype: str) -> bytes:
    """``data`` without the padding after its last field.

    Fast CDR (so every rclpy or rclcpp publisher of a message object) pads a message to
    8 bytes with bytes it leaves uninitialised; rosbags reads and writes the minimal
    encoding and refuses more than 3 bytes past it ("CDR message size mismatch"), so
    ``rosbags-convert`` could not convert such a bag. Bytes that are not a message of the
    type are returned unchanged (the bag keeps what was on the wire)."""
    return cdr_trimmer(msgtype)(data)


def cdr_trimmer(msgtype: str) -> Callable[[bytes], bytes]:
    """:func:`minimal_cdr` for one stream of messages of a type, as a function of the
    bytes alone, its rule chosen once (the recorder makes one per topic and calls it for
    every message; a JointState's remembers the last layout: :class:`cdr.JointStateEnds`)."""
    fast = _MESSAGE_END.get(msgtype)
    if fast is cdr.joint_state_end:
        fast = cdr.JointStateEnds()
    if fast is not None:                       # the loop's own types: lengths only
        def trim(data):
            if len(data) < 4 or data[:2] != _LITTLE_ENDIAN_CDR:
                return data
            try:
                end = fast(data)
            except (CdrError, struct.error):
                return data
            return data[:end] if len(data) > end else data
        return trim
    return _typestore_trimmer(msgtype)


_LITTLE_ENDIAN_CDR = b'\x00\x01'


def _typestore_trimmer(msgtype: str) -> Callable[[bytes], bytes]:
    """A trimmer from the type's definition in the Jazzy typestore."""
    try:
        fixed = TYPESTORE.get_msgdef(msgtype).size_cdr
    except KeyError:
        fixed = 0
    if fixed:                                  # no strings or sequences: a fixed size
        whole = 4 + fixed

        def trim(data):
            if len(data) > whole and data[:2] == _LITTLE_ENDIAN_CDR:
                return data[:whole]
            return data
        return trim

    def trim(data):
        if len(data) < 4 or data[:2] != _LITTLE_ENDIAN_CDR:
            return data
        try:
            msgdef = TYPESTORE.get_msgdef(msgtype)
            end, _ = msgdef.getsize_cdr_to_ros1(memoryview(data)[4:], 0, None, 0, TYPESTORE)
        except (SerdeError, struct.error, ValueError, IndexError, KeyError):
            return data
        return data[:4 + end] if len(data) > 4 + end else data
    return trim


def make_qos(reliable: bool, transient_local: bool = False, depth: int = 0,
             keep_all: bool = False) -> Qos:
    """A rosbags Qos record (what rosbag2 stores as offered_qos_profiles)."""
    zero = QosTime(0, 0)
    infinite = QosTime(0x7FFFFFFF, 0xFFFFFFFF)
    return Qos(history=QosHistory.KEEP_ALL if keep_all else QosHistory.KEEP_LAST,
               depth=depth,
               reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               durability=(QosDurability.TRANSIENT_LOCAL if transient_local
                           else QosDurability.VOLATILE),
               deadline=infinite, lifespan=infinite, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=infinite if depth >= 0 else zero,
               avoid_ros_namespace_conventions=False)


@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list
    trim: Callable[[bytes], bytes]             #: its minimal encoding (:func:`cdr_trimmer`)
    connection: Any = None


#: an MCAP Message record's head: opcode, record length, channel, sequence, log and
#: publish time (the MCAP specification; rosbags writes sequence 0 and one time twice)
_MESSAGE_HEAD = struct.Struct('<BQHIQQ')
_MESSAGE_FIELDS_BYTES = _MESSAGE_HEAD.size - 9     # the record's length counts from here


class _FastMcapWriter(McapWriter):
    """rosbags' MCAP storage writing the same bytes, with one ``struct.pack`` per message
    instead of a BytesIO and five small writes (with :class:`_Writer`, a whole
    :meth:`BagWriter.write` of a Clock took 7 µs here instead of 11)."""

    def write(self, connection, timestamp: int, data) -> None:
        chunk = self.chunk
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        self.channel_stats[connection.id] += 1
        bio = chunk.bio
        chunk.msgs[connection.id].append((timestamp, bio.tell()))
        bio.write(_MESSAGE_HEAD.pack(0x05, _MESSAGE_FIELDS_BYTES + len(data), connection.id,
                                     0, timestamp, timestamp))
        bio.write(data)
        if bio.tell() > 2**20:
            self.close_chunk()


class _Writer(Writer):
    """rosbags' rosbag2 Writer on :class:`_FastMcapWriter`, and without its check that a
    connection is one of its own on every message (a list search with dataclass
    comparisons, about 4 µs a message with a dozen topics): :class:`BagWriter` only writes
    to the connections this writer made."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _FastMcapWriter}

    def write(self, connection, timestamp: int, data) -> None:
        if self.compression_mode == CompressionMode.MESSAGE:
            super().write(connection, timestamp, data)
            return
        self.storage.write(connection, timestamp, data)
        self.counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp


def new_bag_path(path: str, compression: str) -> Path:
    """The path of a bag to create, refused (:class:`BagError`) if it exists or the
    compression is unknown."""
    bag = Path(path)
    if bag.exists():
        raise BagError(f'{bag} exists already, not overwriting')
    if compression not in COMPRESSIONS:
        raise BagError(f'unknown compression {compression!r}')
    return bag


def check_recordable(name: str, msgtype: str) -> None:
    """Refuse (:class:`BagError`) a topic whose type the Jazzy typestore lacks."""
    if msgtype not in TYPESTORE.fielddefs:
        raise BagError(f'{name}: message type {msgtype} is unknown to the Jazzy typestore')


class BagWriter:
    """A rosbag2 bag (metadata v9, MCAP storage) written from serialized messages.

    With a split limit, each part is written by its own rosbags Writer and the parts are
    gathered into the one bag directory (``<name>_<i>.mcap``) with a combined
    ``metadata.yaml`` on :meth:`close`, as rosbag2 lays out a split bag.
    """

    def __init__(self, path: str, compression: str = 'none', max_duration_ns: int = 0,
                 max_size_bytes: int = 0) -> None:
        self.path = new_bag_path(path, compression)
        self.compression = compression
        self.max_duration_ns = int(max_duration_ns)
        self.max_size_bytes = int(max_size_bytes)
        self.split = bool(self.max_duration_ns or self.max_size_bytes)
        self.topics: dict[str, _Topic] = {}
        self.counts: dict[str, int] = defaultdict(int)
        self.parts: list[Path] = []
        self._writer: Writer | None = None
        self._part_start_ns: int | None = None
        self._open_part()

    def _open_part(self) -> None:
        if self.split:
            self.path.mkdir(parents=True, exist_ok=True)
            part = self.path / f'.part_{len(self.parts)}'
        else:
            part = self.path
        writer = _Writer(part, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        if self.compression == 'zstd':
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
        self._writer = writer
        self.parts.append(part)
        self._part_start_ns = None
        for topic in self.topics.values():
            topic.connection = self._add(topic)

    def _add(self, topic: _Topic):
        assert self._writer is not None
        return self._writer.add_connection(topic.name, topic.msgtype, typestore=TYPESTORE,
                                           serialization_format='cdr',
                                           offered_qos_profiles=topic.qos)

    def add_topic(self, name: str, msgtype: str, qos: Sequence[Qos]) -> None:
        """Register a topic (type must be in the Jazzy typestore)."""
        if name in self.topics:
            return
        check_recordable(name, msgtype)
        topic = _Topic(name, msgtype, list(qos), cdr_trimmer(msgtype))
        topic.connection = self._add(topic)
        self.topics[name] = topic

    def write(self, name: str, timestamp_ns: int, data: bytes) -> None:
        """Write one serialized message in its minimal encoding (:func:`minimal_cdr`);
        rotate to a new part when a limit is reached."""
        if self.split and self._part_start_ns is not None and self._due(timestamp_ns):
            self._writer.close()
            self._open_part()
        if self._part_start_ns is None:
            self._part_start_ns = timestamp_ns
        topic = self.topics[name]
        self._writer.write(topic.connection, timestamp_ns, topic.trim(data))
        self.counts[name] += 1

    def flush(self) -> None:
        """Nothing to hand on: every message is with rosbags' writer already (the
        interface of :class:`twolink_bag.writer_process.BackgroundBagWriter`)."""

    def _due(self, timestamp_ns: int) -> bool:
        if self.max_duration_ns and timestamp_ns - self._part_start_ns >= self.max_duration_ns:
            return True
        if self.max_size_bytes:
            storage = self._writer.storage
            size = storage.bio.tell() + storage.chunk.bio.tell()
            return size >= self.max_size_bytes
        return False

    def close(self) -> Path:
        """Finish the bag: summary, metadata.yaml (and gathering of split parts)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self.split:
            _gather_parts(self.path, self.parts)
        return self.path


def _gather_parts(bag: Path, parts: list[Path]) -> None:
    """Move split parts into ``bag`` as ``<name>_<i>.mcap`` with one metadata.yaml."""
    import yaml
    infos = []
    files = []
    for i, part in enumerate(parts):
        info = yaml.safe_load((part / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        src = part / info['relative_file_paths'][0]
        name = f'{bag.name}_{i}.mcap'
        shutil.move(str(src), str(bag / name))
        shutil.rmtree(part)
        infos.append(info)
        files.append({'path': name, 'starting_time': info['starting_time'],
                      'duration': info['duration'], 'message_count': info['message_count']})
    topics: dict[str, dict] = {}
    for info in infos:
        for entry in info['topics_with_message_count']:
            key = entry['topic_metadata']['name']
            if key in topics:
                topics[key]['message_count'] += entry['message_count']
            else:
                topics[key] = dict(entry)
    start = min(i['starting_time']['nanoseconds_since_epoch'] for i in infos)
    end = max(i['starting_time']['nanoseconds_since_epoch'] + i['duration']['nanoseconds']
              for i in infos)
    merged = dict(infos[0])
    merged.update({'relative_file_paths': [f['path'] for f in files], 'files': files,
                   'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': end - start},
                   'message_count': sum(i['message_count'] for i in infos),
                   'topics_with_message_count': list(topics.values())})
    tmp = bag / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': merged}, sort_keys=False))
    tmp.replace(bag / 'metadata.yaml')


# -- recovery ------------------------------------------------------------------------
MCAP_MAGIC = b'\x89MCAP0\r\n'


@dataclass
class RecoveryReport:
    """What :func:`recover` found and wrote."""

    output: str
    files: list[str]
    messages: int
    topics: dict[str, int]
    complete_chunks: int
    truncated_bytes: int


def _string(buf: memoryview, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', buf, off)
    return bytes(buf[off + 4:off + 4 + n]).decode(), off + 4 + n


def _records(buf: memoryview, off: int, end: int) -> Iterable[tuple[int, memoryview, int]]:
    """(opcode, body, next offset) of complete records in buf[off:end]."""
    while off + 9 <= end:
        op = buf[off]
        (length,) = struct.unpack_from('<Q', buf, off + 1)
        body_end = off + 9 + length
        if body_end > end:
            return
        yield op, buf[off + 9:body_end], body_end
        off = body_end


def scan_mcap(data: bytes, schemas: dict, channels: dict,
               messages: list) -> tuple[int, int, bool]:
    """Collect schema, channel and message records from a possibly truncated MCAP file.

    Returns (complete chunks, bytes after the last complete record, footer reached).
    """
    if not data.startswith(MCAP_MAGIC):
        raise BagError('not an MCAP file (bad magic)')
    buf = memoryview(data)
    off = len(MCAP_MAGIC)
    chunks = 0
    last = off
    complete = False

    def handle(op: int, body: memoryview) -> None:
        if op == 0x03:                                    # Schema
            sid = struct.unpack_from('<H', body, 0)[0]
            name, o = _string(body, 2)
            enc, o = _string(body, o)
            (n,) = struct.unpack_from('<I', body, o)
            schemas[sid] = (name, enc, bytes(body[o + 4:o + 4 + n]).decode())
        elif op == 0x04:                                  # Channel
            cid, sid = struct.unpack_from('<HH', body, 0)
            topic, o = _string(body, 4)
            _enc, o = _string(body, o)
            (mlen,) = struct.unpack_from('<I', body, o)
            meta, mo, mend = {}, o + 4, o + 4 + mlen
            while mo < mend:
                key, mo = _string(body, mo)
                value, mo = _string(body, mo)
                meta[key] = value
            channels[cid] = (sid, topic, meta)
        elif op == 0x05:                                  # Message
            cid, _seq, log_time = struct.unpack_from('<HIQ', body, 0)
            messages.append((cid, log_time, bytes(body[22:])))

    for op, body, nxt in _records(buf, off, len(buf)):
        if op == 0x06:                                    # Chunk
            _s, _e, usize, _crc = struct.unpack_from('<QQQI', body, 0)
            comp, o = _string(body, 28)
            (rlen,) = struct.unpack_from('<Q', body, o)
            raw = bytes(body[o + 8:o + 8 + rlen])
            if comp == 'zstd':
                import zstandard
                raw = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
            elif comp == 'lz4':
                import lz4.frame
                raw = lz4.frame.decompress(raw)
            elif comp:
                raise BagError(f'unsupported chunk compression {comp!r}')
            inner = memoryview(raw)
            for iop, ibody, _ in _records(inner, 0, len(inner)):
                handle(iop, ibody)
            chunks += 1
        elif op == 0x02:                                  # Footer: file is complete
            last = nxt + len(MCAP_MAGIC)
            complete = True
            break
        else:
            handle(op, body)
        last = nxt
    return chunks, max(0, len(buf) - last), complete


def recover(bag: str, output: str | None = None) -> RecoveryReport:
    """Rebuild a readable bag from the MCAP file(s) of ``bag``, truncated or not.

    Every message of every complete record (chunk) on disk is kept; the truncated tail is
    dropped. The result is a new bag at ``output`` (default ``<bag>_recovered``); the input
    is never modified. On failure nothing is left at ``output``.
    """
    src = Path(bag)
    if not src.exists():
        raise BagError(f'{bag}: no such bag')
    files = sorted(src.rglob('*.mcap')) if src.is_dir() else [src]
    if not files:
        raise BagError(f'{bag}: no .mcap file to recover')
    out = Path(output) if output else src.with_name(src.name.rstrip('/') + '_recovered')
    if out.exists():
        raise BagError(f'{out} exists already, not overwriting')
    schemas: dict = {}
    messages: list = []
    per_file_channels = []
    chunks = truncated = 0
    for path in files:
        channels: dict = {}
        file_msgs: list = []
        c, t, _ = scan_mcap(path.read_bytes(), schemas, channels, file_msgs)
        chunks += c
        truncated += t
        per_file_channels.append(channels)
        messages.extend((channels, m) for m in file_msgs)
    tmp = out.with_name('.' + out.name + '.partial')
    if tmp.exists():
        shutil.rmtree(tmp)
    topics: dict[str, int] = defaultdict(int)
    try:
        writer = BagWriter(str(tmp))
        for channels in per_file_channels:
            for sid, topic, meta in channels.values():
                msgtype = schemas[sid][0] if sid in schemas else None
                if msgtype is None or msgtype not in TYPESTORE.fielddefs:
                    continue
                writer.add_topic(topic, msgtype, _qos_from_meta(meta))
        for channels, (cid, log_time, data) in sorted(messages, key=lambda m: m[1][1]):
            if cid not in channels or channels[cid][1] not in writer.topics:
                continue
            topic = channels[cid][1]
            writer.write(topic, log_time, data)
            topics[topic] += 1
        writer.close()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return RecoveryReport(str(out), [str(f) for f in files], sum(topics.values()),
                          dict(topics), chunks, truncated)


def _qos_from_meta(meta: dict) -> list[Qos]:
    """offered_qos_profiles of an MCAP channel's metadata (v9 YAML list), else none."""
    text = meta.get('offered_qos_profiles', '')
    if not text:
        return []
    try:
        from rosbags.rosbag2.metadata import parse_qos
        return list(parse_qos(text))
    except Exception:                                     # unknown form: keep the data
        return []

