"""What the session's probe keeps of a topic: raw CDR bytes as they arrive, deserialized
on first use (taking bytes is cheap enough at 1 kHz; deserializing is not)."""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
from typing import Any

from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message

from twolink_core.wire.cdr import header_stamp_ns

#: the probe's recording subscriptions: deep enough for a whole test run, reliable
PROBE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100_000,
                       reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class Recorded:
    """One topic as the probe received it: raw CDR bytes (cheap to take at 1 kHz) and
    probe receive times; :attr:`messages` deserializes them on first use."""

    topic: str
    msg_type: Any
    raw: list = field(default_factory=list)
    received_ns: list = field(default_factory=list)
    _decoded: list = field(default_factory=list)
    subscription: Any = None

    def __len__(self) -> int:
        return len(self.raw)

    @property
    def messages(self) -> list:
        """Deserialized messages, in arrival order."""
        if len(self._decoded) < len(self.raw):
            self._decoded.extend(deserialize_message(b, self.msg_type)
                                 for b in self.raw[len(self._decoded):])
        return self._decoded

    def last_stamp_ns(self) -> int:
        """Header stamp of the newest message (-1 if none); header-carrying types only."""
        return header_stamp_ns(self.raw[-1]) if self.raw else -1
