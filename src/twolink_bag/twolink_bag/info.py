"""``twolink bag info``: what ``ros2 bag info`` prints, for MCAP and sqlite3 rosbag2 bags,
read with rosbags (metadata.yaml and the storage files)."""
from __future__ import annotations

from dataclasses import asdict
from dataclasses import dataclass
from dataclasses import field
from pathlib import Path

from twolink_bag.bagio import BagError

NS_PER_S = 1_000_000_000


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int
    serialization_format: str
    offered_qos_profiles: list[dict] = field(default_factory=list)


@dataclass
class BagInfo:
    path: str
    storage: str
    files: list[str]
    size_bytes: int
    duration_s: float
    start_ns: int
    end_ns: int
    messages: int
    compression: str
    topics: list[TopicInfo]

    def as_dict(self) -> dict:
        return asdict(self)

    def text(self) -> str:
        """The ``ros2 bag info`` layout."""
        def when(ns: int) -> str:
            import datetime
            t = datetime.datetime.fromtimestamp(ns / NS_PER_S, tz=datetime.UTC)
            return f'{t:%b %d %Y %H:%M:%S.%f} ({ns / NS_PER_S:.9f})'
        lines = [f'Files:             {", ".join(self.files)}',
                 f'Bag size:          {self.size_bytes / 1024:.1f} KiB',
                 f'Storage id:        {self.storage}',
                 f'Duration:          {self.duration_s:.9f}s',
                 f'Start:             {when(self.start_ns)}',
                 f'End:               {when(self.end_ns)}',
                 f'Messages:          {self.messages}',
                 f'Compression:       {self.compression or "none"}',
                 'Topic information: ' + ('' if self.topics else '(none)')]
        for i, t in enumerate(self.topics):
            qos = '; '.join(_qos_text(q) for q in t.offered_qos_profiles) or 'unknown'
            lines.append(('' if i == 0 else ' ' * 19) +
                         f'Topic: {t.name} | Type: {t.type} | Count: {t.count} | '
                         f'Serialization Format: {t.serialization_format} | QoS: {qos}')
        return '\n'.join(lines)


def _qos_text(q: dict) -> str:
    return f'{q.get("reliability", "?")}, {q.get("durability", "?")}, depth {q.get("depth")}'


def _qos_dicts(profiles) -> list[dict]:
    out = []
    for q in profiles or []:
        out.append({'history': getattr(q.history, 'name', str(q.history)).lower(),
                    'depth': q.depth,
                    'reliability': getattr(q.reliability, 'name', str(q.reliability)).lower(),
                    'durability': getattr(q.durability, 'name', str(q.durability)).lower()})
    return out


def bag_info(path: str) -> BagInfo:
    """Metadata of the bag at ``path``; :class:`BagError` with one line if unreadable."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    bag = Path(path)
    if not bag.exists():
        raise BagError(f'{path}: no such bag')
    import yaml
    try:
        with open(bag / 'metadata.yaml') as f:
            meta = yaml.safe_load(f)['rosbag2_bagfile_information']
        with Reader(bag) as reader:
            topics = [TopicInfo(c.topic, c.msgtype, c.msgcount,
                                getattr(c.ext, 'serialization_format', 'cdr'),
                                _qos_dicts(getattr(c.ext, 'offered_qos_profiles', [])))
                      for c in sorted(reader.connections, key=lambda c: c.topic)]
            files = [f['path'] for f in meta.get('files', [])] or \
                list(meta.get('relative_file_paths', []))
            size = sum((bag / f).stat().st_size for f in files if (bag / f).exists())
            start = reader.start_time if reader.message_count else 0
            end = reader.end_time if reader.message_count else 0
            return BagInfo(str(bag), meta.get('storage_identifier', ''), files, size,
                           (end - start) / NS_PER_S, start, end, reader.message_count,
                           meta.get('compression_format', ''), topics)
    except (ReaderError, KeyError, TypeError, ValueError, OSError, yaml.YAMLError) as err:
        raise BagError(f'{path}: not a readable rosbag2 bag ({" ".join(str(err).split())})'
                       ) from None
