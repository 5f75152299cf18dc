"""A bag written by a process of its own: the recorder's part of each message is a list
append, the rest of :class:`~twolink_bag.bagio.BagWriter` (trimming to minimal CDR, MCAP
records, chunks, compression, splitting) runs on another core.

Measured in lockstep, composed (2026-12-22): the graph with the recorder ran 6.3-8.7 x
real time, and 11.8-12.0 x with the recorder's writes made no-ops; the writing, in the
executor thread, was a third of every step. :class:`BackgroundBagWriter` has
``BagWriter``'s interface (``add_topic``, ``write``, ``close``, ``counts``) and hands the
messages over a pipe in batches to ``python -m twolink_bag.writer_process``, which feeds
one ``BagWriter``. Nothing is lost: a full pipe blocks the writer's caller (the
recorder's callback), which is the flow control the lockstep graph already has (the
plant waits for the recorder's progress). Records on the pipe: a head
(:data:`RECORD_HEAD`: topic index, log time [ns], length) and the bytes; index
:data:`CONTROL` carries a pickled command (a topic to add, or close).

The recorder can have the writer make the bag's /tf and /robot_description from the
joint states too (:meth:`BackgroundBagWriter.add_transforms`): building and serializing
a TFMessage through rosbags' type store, at 100 Hz of graph time, was 7 % of the
composed graph's executor thread, a third of what the recorder still took there.

If the recorder dies (SIGKILL), the pipe closes with everything it had handed over in
it; the writer process writes that, closes the bag properly (summary, metadata.yaml)
and says so on stderr: the bag then lacks only what was still in the recorder's batch
(at most :data:`BATCH_MESSAGES` messages). Killed itself, it leaves the MCAP file
without its summary, as rosbag2 does, for ``twolink bag recover``.
"""
from __future__ import annotations

from collections import defaultdict
import fcntl
import json
import math
from pathlib import Path
import pickle
import signal
import struct
import subprocess
import sys
import time

from twolink_bag.bagio import BagError
from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import check_recordable
from twolink_bag.bagio import new_bag_path

#: one record's head on the pipe: topic index, log time [ns], payload length
RECORD_HEAD = struct.Struct('<HqI')
#: the topic index of a command record (its payload a pickled tuple)
CONTROL = 0xFFFF
#: messages gathered before one write to the pipe (a few ms of the graph in realtime)
BATCH_MESSAGES = 256
#: the pipe's buffer asked for (Linux's default limit for a user; 64 KiB otherwise)
PIPE_BYTES = 1 << 20


class BackgroundBagWriter:
    """:class:`~twolink_bag.bagio.BagWriter`'s interface, written by a child process.

    ``counts`` are the messages handed over per topic; :meth:`close` checks that the
    writer wrote every one of them and raises :class:`~twolink_bag.bagio.BagError`
    (with the child's reason) if not, or if the child failed.
    """

    def __init__(self, path: str, compression: str = 'none', max_duration_ns: int = 0,
                 max_size_bytes: int = 0) -> None:
        # refused here at once, as BagWriter refuses them (the child checks again)
        self.path = new_bag_path(path, compression)
        self._proc = subprocess.Popen(
            [sys.executable, '-m', 'twolink_bag.writer_process'], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, close_fds=True)
        try:
            fcntl.fcntl(self._proc.stdin.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass                                  # the default buffer works, blocks sooner
        self._index: dict[str, int] = {}
        self.counts: dict[str, int] = defaultdict(int)
        self._pending: list[bytes] = []
        self._waiting = 0
        self._closed = False
        self._error: str | None = None            # why the writer process failed
        self._command(('open', str(self.path), compression, int(max_duration_ns),
                       int(max_size_bytes)))

    @property
    def pid(self) -> int:
        """The writer process's id."""
        return self._proc.pid

    def _command(self, command: tuple) -> None:
        payload = pickle.dumps(command)
        self._pending.append(RECORD_HEAD.pack(CONTROL, 0, len(payload)))
        self._pending.append(payload)
        self.flush()

    def add_topic(self, name: str, msgtype: str, qos) -> None:
        """Register a topic (checked here against the Jazzy typestore, as BagWriter does)."""
        if name in self._index:
            return
        check_recordable(name, msgtype)
        self._index[name] = len(self._index)
        self._command(('topic', name, msgtype, list(qos)))

    def add_transforms(self, states_topic: str, robot, rate_hz: float, tf: bool = True,
                       description: bool = True) -> None:
        """/tf and /robot_description from ``states_topic``'s messages
        (:class:`~twolink_bag.transforms.BagTransforms`), made in the writer process too:
        the recorder hands over the joint states only."""
        self._command(('transforms', states_topic, robot, float(rate_hz), bool(tf),
                       bool(description)))

    def write(self, name: str, timestamp_ns: int, data: bytes) -> None:
        """Queue one serialized message; a full batch goes to the writer process."""
        self._pending.append(RECORD_HEAD.pack(self._index[name], timestamp_ns, len(data)))
        self._pending.append(data)
        self.counts[name] += 1
        self._waiting += 1
        if self._waiting >= BATCH_MESSAGES:
            self.flush()

    def flush(self) -> None:
        """Hand what is queued to the writer process (blocks while its pipe is full)."""
        if not self._pending:
            return
        data = b''.join(self._pending)
        self._pending.clear()
        self._waiting = 0
        try:
            self._proc.stdin.write(data)
            self._proc.stdin.flush()
        except (BrokenPipeError, ValueError):
            self._fail('the bag writer process stopped')

    def _fail(self, what: str):
        self._closed = True
        try:
            out = self._proc.stdout.read()
            self._proc.wait(timeout=30)
        except (subprocess.TimeoutExpired, ValueError, OSError):
            self._proc.kill()
            out = b''
        reason = _result(out).get('error') or f'exit status {self._proc.returncode}'
        self._error = f'{self.path}: {what} ({reason})'
        raise BagError(self._error)

    def close(self) -> Path:
        """Finish the bag (the writer process writes its summary and metadata.yaml) and
        wait for the writer process; returns the bag's path."""
        if self._error:
            raise BagError(self._error)
        if self._closed:
            return self.path
        self._command(('close',))
        self._closed = True
        self._proc.stdin.close()
        out = self._proc.stdout.read()
        self._proc.wait()
        result = _result(out)
        if self._proc.returncode != 0 or 'counts' not in result:
            raise BagError(f'{self.path}: the bag writer failed '
                           f'({result.get("error") or f"exit status {self._proc.returncode}"})')
        written = result['counts']
        short = {name: (written.get(name, 0), n) for name, n in self.counts.items()
                 if written.get(name, 0) != n}
        if short:
            raise BagError(f'{self.path}: the bag writer wrote other counts than it was '
                           f'handed (written, handed): {short}')
        self.counts = defaultdict(int, written)   # with what it wrote itself (/tf)
        return Path(result['path'])


def _result(out: bytes) -> dict:
    """The writer process's last line of JSON on stdout, or {}."""
    for line in reversed(out.decode(errors='replace').splitlines()):
        try:
            return json.loads(line)
        except ValueError:
            continue
    return {}


def serve(stream, reply) -> int:
    """The writer process: records from ``stream`` into one BagWriter until a close
    command, or the end of the stream (the recorder died: the bag is closed all the
    same); one line of JSON to ``reply``. Returns the exit status."""
    from twolink_bag.transforms import BagTransforms
    writer = None
    transforms, states_topic, warned_s = None, None, -math.inf
    names: list[str] = []
    head_size = RECORD_HEAD.size
    unpack = RECORD_HEAD.unpack
    closed = False
    try:
        while True:
            head = stream.read(head_size)
            if len(head) < head_size:
                break
            index, stamp, length = unpack(head)
            data = stream.read(length)
            if len(data) < length:
                break
            if writer is None and index != CONTROL:
                raise BagError('a message before the bag was opened')
            if index != CONTROL:
                name = names[index]
                writer.write(name, stamp, data)
                if name == states_topic:
                    warning = transforms.take(name, stamp, data)
                    if warning and time.monotonic() - warned_s > 1.0:
                        warned_s = time.monotonic()
                        print(f'twolink bag writer: {warning}', file=sys.stderr, flush=True)
                continue
            command = pickle.loads(data)
            if writer is None and command[0] != 'open':
                raise BagError(f'{command[0]!r} before the bag was opened')
            if command[0] == 'open':
                writer = BagWriter(command[1], command[2], command[3], command[4])
            elif command[0] == 'topic':
                writer.add_topic(command[1], command[2], command[3])
                names.append(command[1])
            elif command[0] == 'transforms':
                states_topic = command[1]
                transforms = BagTransforms(writer, *command[2:])
            elif command[0] == 'close':
                closed = True
                break
        if writer is None:
            raise BagError('no bag was opened')
        if not closed:
            print(f'twolink bag writer: the recorder stopped without closing {writer.path}; '
                  f'closing it with the {sum(writer.counts.values())} messages it handed '
                  'over', file=sys.stderr, flush=True)
        path = writer.close()
        reply.write(json.dumps({'path': str(path), 'counts': dict(writer.counts)}) + '\n')
        reply.flush()
        return 0
    except (BagError, OSError, ValueError, IndexError, pickle.UnpicklingError) as err:
        reply.write(json.dumps({'error': str(err) or type(err).__name__}) + '\n')
        reply.flush()
        return 2


if __name__ == '__main__':
    # a Ctrl-C or SIGTERM for the recorder's process group: the writer goes on until the
    # recorder, closing its bag, closes the pipe (or dies: the pipe closes too)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(serve(sys.stdin.buffer, sys.stdout))
