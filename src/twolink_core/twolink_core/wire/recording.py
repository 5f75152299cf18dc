"""What the recorder is configured with (the parameter file's ``recorder`` section) and
which topics it records: ROS-free, shared by the recorder node and the graph runner."""
from __future__ import annotations

from dataclasses import dataclass
import re

from twolink_core import interfaces
from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.errors import ParameterError

COMPRESSIONS = ('none', 'zstd')
#: The recorder publishes on ``recorder/progress`` the stamp of every this many joint_states
#: it has written (a lockstep plant paces on it; a runner waits on it before it stops).
PROGRESS_EVERY = 20


@dataclass(frozen=True)
class RecorderConfig(Config):
    """What ``ros2 bag record`` users expect: output, topic selection, split, compression."""

    output: str = spec('', 'Bag directory to create (default: bags/twolink_<wall time>)')
    topics: tuple = spec((), 'Topics to record (empty: all, or those matching regex)')
    regex: str = spec('', 'Record topics matching this regular expression')
    exclude_regex: str = spec('', 'Do not record topics matching this regular expression')
    max_bag_duration_s: float = spec(0.0, 'Split the bag after this much recorded time '
                                     '(0: never)', lo=0.0, hi=1.0e9, unit='s')
    max_bag_size_bytes: int = spec(0, 'Split the bag at this file size (0: never)', lo=0,
                                   hi=2 ** 62, unit='B')
    compression: str = spec('none', 'MCAP chunk compression', choices=COMPRESSIONS)
    transforms: bool = spec(True, 'Also write /tf (the arm\'s frames from joint_states, as '
                            'robot_state_publisher computes them) and /robot_description '
                            '(the URDF, latched), so Foxglove or RViz show the arm')
    tf_rate_hz: float = spec(100.0, 'Rate of the /tf written (joint_states decimated)',
                             lo=0.0, lo_open=True, hi=10000.0, unit='Hz')
    discovery_period_s: float = spec(0.1, 'How often new topics are looked for', lo=0.01,
                                     hi=60.0, unit='s')
    writer_process: bool = spec(True, 'Write the bag from a process of its own (the MCAP '
                                'work on another core); false: in the recorder\'s thread, '
                                'as on a one-core machine is cheaper')

    def validate(self) -> None:
        for name in ('regex', 'exclude_regex'):
            try:
                re.compile(getattr(self, name))
            except re.error as err:
                raise ParameterError(self._prefix + name, getattr(self, name),
                                     f'not a regular expression: {err}') from None


def selects(cfg: RecorderConfig, topic: str, namespace: str = '/') -> bool:
    """Whether a recorder with ``cfg`` in ``namespace`` records ``topic`` (absolute name).
    The live view's decimated copies (:func:`~twolink_core.interfaces.live_topic`) only
    when named in ``topics``: a bag holds each stream once, whole."""
    ns = namespace.rstrip('/')
    if cfg.topics:
        wanted = {t if t.startswith('/') else f'{ns}/{t}' for t in cfg.topics}
        if topic not in wanted:
            return False
    elif topic in {f'{ns}/{interfaces.live_topic(t)}' for t in interfaces.LIVE_STREAMS}:
        return False
    if cfg.regex and not re.search(cfg.regex, topic):
        return False
    return not (cfg.exclude_regex and re.search(cfg.exclude_regex, topic))
