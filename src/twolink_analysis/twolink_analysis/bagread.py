"""Read any rosbag2 bag (MCAP or sqlite3, ours or ``ros2 bag record``'s) into numpy arrays.

Reading is the part that grows with run length, so messages are not deserialized one by
one: raw CDR records of one topic that share a byte layout (fixed joint names, frame id)
are stacked into one 2-D byte array and their fields sliced out with numpy views; only
records with an irregular layout fall back to the rosbags deserializer.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from dataclasses import field
from pathlib import Path
import struct

import numpy as np
from numpy.typing import NDArray

from twolink_bag.bagio import BagError
from twolink_core.wire import cdr

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64 = 'std_msgs/msg/Float64'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
CLOCK = 'rosgraph_msgs/msg/Clock'
DECODED_TYPES = (JOINT_STATE, FLOAT64, FLOAT64_ARRAY, CLOCK)


@dataclass
class TopicData:
    """One topic as arrays: log times [ns] and the decoded fields (python-control style)."""

    name: str
    msgtype: str
    log_time: NDArray
    stamp: NDArray | None = None
    fields: dict[str, NDArray] = field(default_factory=dict)
    joint_names: tuple = ()

    def __len__(self) -> int:
        return len(self.log_time)


@dataclass
class BagData:
    """Every topic of a bag (decoded where the type is known, counted otherwise)."""

    path: str
    topics: dict[str, TopicData]
    counts: dict[str, int]
    storage: str

    def find(self, relative: str) -> TopicData | None:
        """The topic ``<namespace>/<relative>`` in whatever namespace the run used.

        Of several matches the one with the shortest namespace wins, so ``joint_states``
        is the plant's ``/twolink/joint_states``, not ``/twolink/encoder/joint_states``.
        """
        rel = relative.lstrip('/')
        hits = [t for name, t in self.topics.items()
                if name == '/' + rel or name.endswith('/' + rel)]
        return min(hits, key=lambda t: len(t.name)) if hits else None


def _stack(raws: list[bytes]) -> NDArray:
    return np.frombuffer(b''.join(raws), dtype=np.uint8).reshape(len(raws), len(raws[0]))


def _decode_group(msgtype: str, raws: list[bytes]) -> dict:
    """Decode records of identical length; raise ValueError if their layout differs."""
    block = _stack(raws)
    out: dict = {}
    if msgtype in (JOINT_STATE, CLOCK):
        at = cdr.STAMP_OFFSET
        out['stamp'] = (block[:, at:at + 4].copy().view('<i4')[:, 0].astype(np.int64)
                        * 10 ** 9 + block[:, at + 4:at + 8].copy().view('<u4')[:, 0])
    if msgtype == JOINT_STATE:
        names, arrays = cdr.joint_state_layout(raws[0])
        first_array = min(o for o, _ in arrays.values())
        if not (block[:, 12:first_array] == block[0, 12:first_array]).all():
            raise ValueError('layout differs')
        out['names'] = names
        for name, (off, n) in arrays.items():
            out[name] = block[:, off:off + 8 * n].copy().view('<f8').reshape(len(raws), n)
    elif msgtype == FLOAT64:
        at = cdr.FLOAT64_OFFSET
        out['data'] = block[:, at:at + 8].copy().view('<f8')[:, 0]
    elif msgtype == FLOAT64_ARRAY:
        # layout (dims, data_offset) is identical when the header bytes match
        start, n = cdr.float64_multiarray_layout(raws[0])
        if not (block[:, :start] == block[0, :start]).all():
            raise ValueError('layout differs')
        out['data'] = block[:, start:start + 8 * n].copy().view('<f8').reshape(len(raws), n)
    return out


def _decode_slow(msgtype: str, raws: list[bytes]) -> dict:
    from twolink_bag.bagio import TYPESTORE
    msgs = [TYPESTORE.deserialize_cdr(r, msgtype) for r in raws]
    out: dict = {}
    if msgtype in (JOINT_STATE, CLOCK):
        stamp = [(m.header.stamp if msgtype == JOINT_STATE else m.clock) for m in msgs]
        out['stamp'] = np.array([s.sec * 10 ** 9 + s.nanosec for s in stamp], dtype=np.int64)
    if msgtype == JOINT_STATE:
        out['names'] = tuple(msgs[0].name)
        for name in ('position', 'velocity', 'effort'):
            rows = [np.asarray(getattr(m, name), float) for m in msgs]
            width = max((len(r) for r in rows), default=0)
            out[name] = np.array([np.pad(r, (0, width - len(r)), constant_values=np.nan)
                                  for r in rows]).reshape(len(rows), width)
    elif msgtype == FLOAT64:
        out['data'] = np.array([m.data for m in msgs], float)
    elif msgtype == FLOAT64_ARRAY:
        out['data'] = np.array([np.asarray(m.data, float) for m in msgs])
    return out


def _decode(msgtype: str, raws: list[bytes]) -> dict:
    """Decode all records of a topic, in order, fast where layouts repeat."""
    if not raws:
        return {}
    groups: dict[int, list[int]] = defaultdict(list)
    for i, raw in enumerate(raws):
        groups[len(raw)].append(i)
    parts = []
    for idx in groups.values():
        subset = [raws[i] for i in idx]
        try:
            parts.append((idx, _decode_group(msgtype, subset)))
        except (ValueError, struct.error, IndexError):       # CdrError is a ValueError
            parts.append((idx, _decode_slow(msgtype, subset)))
    if len(parts) == 1:
        return parts[0][1]
    order = np.concatenate([np.asarray(i) for i, _ in parts])
    inverse = np.argsort(order, kind='stable')
    out: dict = {'names': parts[0][1].get('names', ())}
    for key in parts[0][1]:
        if key == 'names':
            continue
        values = [p[key] for _, p in parts]
        widths = {v.shape[1:] for v in values}
        if len(widths) != 1:
            raise BagError(f'{msgtype}: arrays change size within the topic')
        out[key] = np.concatenate(values)[inverse]
    return out


def _mcap_files(p: Path) -> list[Path] | None:
    """The bag's MCAP files in order, or None when it is not an MCAP bag."""
    if p.is_file():
        return [p] if p.suffix == '.mcap' else None
    meta = p / 'metadata.yaml'
    if meta.exists():
        import yaml
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            names = info['relative_file_paths']
        except Exception as err:
            raise BagError(f'{p}: metadata.yaml is not valid rosbag2 metadata '
                           f'({type(err).__name__}: {err})') from None
        if info.get('storage_identifier') != 'mcap' or info.get('compression_mode'):
            return None
        files = [p / name for name in names]
        missing = [str(f) for f in files if not f.exists()]
        if missing:
            raise BagError(f'{p}: storage file missing: {missing[0]}')
        return files
    return None


def _read_mcap(files: list[Path], topics) -> tuple[dict, dict, dict]:
    """Raw messages per topic from MCAP files (a record walk, no per-message objects)."""
    from twolink_bag.bagio import scan_mcap
    raws: dict[str, list] = defaultdict(list)
    times: dict[str, list] = defaultdict(list)
    types: dict[str, str] = {}
    for path in files:
        schemas: dict = {}
        channels: dict = {}
        messages: list = []
        _, _, complete = scan_mcap(path.read_bytes(), schemas, channels, messages)
        if not complete:
            raise BagError(f'{path}: truncated MCAP file (no footer); '
                           'rebuild it with `twolink bag recover`')
        names = {}
        for cid, (sid, topic, _meta) in channels.items():
            if topics is None or topic in topics:
                names[cid] = topic
                types[topic] = schemas[sid][0] if sid in schemas else '?'
        for cid, log_time, data in messages:
            topic = names.get(cid)
            if topic is not None:
                raws[topic].append(data)
                times[topic].append(log_time)
    return raws, times, types


def read_bag(path: str, topics: tuple[str, ...] | None = None) -> BagData:
    """Read a bag directory (or a single .mcap / .db3 file) into :class:`BagData`."""
    p = Path(path)
    if not p.exists():
        raise BagError(f'{path}: no such file or directory')
    files = _mcap_files(p)
    if files:
        raws, times, types = _read_mcap(files, topics)
        return _build(p, raws, times, types, 'mcap')
    return _read_with_rosbags(p, topics)


def _read_with_rosbags(p: Path, topics) -> BagData:
    """Any other storage (sqlite3, compressed bags) through the rosbags reader."""
    path = str(p)
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    try:
        reader = Reader(p)
    except ReaderError as err:
        raise BagError(f'{path}: not a readable rosbag2 bag ({err})') from None
    except Exception as err:                             # corrupt metadata etc.
        raise BagError(f'{path}: not a readable rosbag2 bag ({type(err).__name__}: '
                       f'{err})') from None
    raws: dict[str, list] = defaultdict(list)
    times: dict[str, list] = defaultdict(list)
    types: dict[str, str] = {}
    try:
        with reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for c in conns:
                types[c.topic] = c.msgtype
            for conn, timestamp, raw in reader.messages(connections=conns):
                raws[conn.topic].append(bytes(raw))
                times[conn.topic].append(timestamp)
    except BagError:
        raise
    except Exception as err:
        raise BagError(f'{path}: bag is corrupt or truncated ({type(err).__name__}: '
                       f'{err}); try `twolink bag recover`') from None
    suffixes = [q.suffix for q in (p.iterdir() if p.is_dir() else [p])]
    storage = 'mcap' if '.mcap' in suffixes else 'sqlite3' if '.db3' in suffixes else 'unknown'
    return _build(p, raws, times, types, storage)


def _build(p: Path, raws: dict, times: dict, types: dict, storage: str) -> BagData:
    """Decode the raw messages of each topic into :class:`TopicData`."""
    data: dict[str, TopicData] = {}
    counts = {topic: len(raws.get(topic, ())) for topic in types}
    for topic, msgtype in types.items():
        if msgtype not in DECODED_TYPES or not raws.get(topic):
            continue
        try:
            fields = _decode(msgtype, raws[topic])
        except BagError:
            raise
        except Exception as err:
            raise BagError(f'{topic}: cannot decode {msgtype} ({err})') from None
        names = fields.pop('names', ())
        stamp = fields.pop('stamp', None)
        data[topic] = TopicData(topic, msgtype, np.asarray(times[topic], dtype=np.int64),
                                stamp, fields, tuple(names))
    if not types:
        raise BagError(f'{p}: the bag holds no topics')
    return BagData(str(p), data, counts, storage)
