"""The virtual microcontroller as a process the runner starts and ends: ``--hardware sim``
(the firmware core on the host, :mod:`twolink_hardware.mcu_sim`), ``--hardware qemu``
(the firmware cross-compiled, on an emulated Cortex-M3: :mod:`twolink_hardware.qemu_mcu`),
and the hardware tests."""
from __future__ import annotations

from collections.abc import Sequence
import os
import select
import signal
import subprocess
import sys
import time

#: the virtual MCU's tick loop runs above the host's realtime threads (a board of its own
#: never waits for the host's CPU); see twolink_hardware.mcu_sim.take_timer_priority
MCU_PRIORITY = 60
#: ``--hardware`` values that start a virtual MCU: the module that serves it
BOARDS = {'sim': 'twolink_hardware.mcu_sim', 'qemu': 'twolink_hardware.qemu_mcu'}


class VirtualMcuProcess:
    """``python -m twolink_hardware.mcu_sim`` (or ``qemu_mcu``: ``board``, a key of
    :data:`BOARDS`) with a parameter file and overrides; its first stdout line is the
    device path; fault commands go to its stdin."""

    def __init__(self, params_file: str | None = None, overrides: Sequence[str] = (),
                 log_dir: str | None = None, extra_args: Sequence[str] = (),
                 board: str = 'sim') -> None:
        module = BOARDS[board]
        self.argv = [sys.executable, '-m', module,
                     '--realtime-priority', str(MCU_PRIORITY)]
        if params_file:
            self.argv += ['--params', params_file]
        for item in overrides:
            self.argv += ['--set', item]
        self.argv += list(extra_args)
        #: the board's name in logs and exit reports: mcu_sim or qemu_mcu
        self.name = module.rsplit('.', 1)[1]
        self.log_path = os.path.join(log_dir, f'{self.name}.log') if log_dir else os.devnull
        self.popen: subprocess.Popen | None = None
        self.device_path = ''

    def start(self, timeout_s: float = 30.0) -> str:
        """Start it and return its device path."""
        if self.log_path != os.devnull:
            os.makedirs(os.path.dirname(self.log_path), exist_ok=True)
        log = open(self.log_path, 'ab')           # noqa: SIM115 (the child owns it)
        self.popen = subprocess.Popen(self.argv, stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, stderr=log,
                                      start_new_session=True)
        log.close()
        deadline = time.monotonic() + timeout_s
        line = b''
        while not line.endswith(b'\n'):
            left = deadline - time.monotonic()
            if left <= 0 or self.popen.poll() is not None:
                self.stop()
                raise RuntimeError(f'the virtual MCU did not start (see {self.log_path})')
            if select.select([self.popen.stdout], [], [], min(left, 0.5))[0]:
                chunk = os.read(self.popen.stdout.fileno(), 1)
                if not chunk:
                    continue
                line += chunk
        self.device_path = line.decode().strip()
        return self.device_path

    @property
    def pid(self) -> int:
        return self.popen.pid if self.popen else -1

    def send(self, command: str) -> None:
        """One fault switch (``reset``, ``stall 500``, ``unplug 1000``, ``estop on`` ...)."""
        assert self.popen is not None and self.popen.stdin is not None
        self.popen.stdin.write(command.encode() + b'\n')
        self.popen.stdin.flush()

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """End it by its own pid: SIGTERM, then SIGKILL."""
        if self.popen is None:
            return None
        if self.popen.poll() is None:
            try:
                os.kill(self.popen.pid, signal.SIGTERM)
                self.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.kill(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
            except ProcessLookupError:
                pass
        for stream in (self.popen.stdin, self.popen.stdout):
            if stream is not None:
                stream.close()
        return self.popen.returncode
