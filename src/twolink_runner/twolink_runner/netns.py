"""Two network hosts on this machine: network namespaces joined by a veth pair (for the
multi-host tests and benchmark).

:class:`TwoHosts` creates two namespaces, each with its loopback and one end of a veth
pair on a private /24, and removes them (which removes the veth) when closed. The
namespaces have no other interface and no default route, so the graph's traffic can only
go over the test's own veth and loopback. Needs root (``ip netns``); :func:`available`
says whether this machine can.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import os
import shutil
import signal
import subprocess
import time


def available() -> str | None:
    """None if namespaces can be made here, else the reason they cannot."""
    if os.geteuid() != 0:
        return 'network namespaces need root'
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is missing'
    probe = f'tlprobe{os.getpid()}'
    made = subprocess.run(['ip', 'netns', 'add', probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f'ip netns add failed: {made.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)
    return None


def ip(*args: str) -> None:
    """Run ``ip ARGS``; a failure raises with ip's message."""
    done = subprocess.run(['ip', *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip()}')


@dataclass
class TwoHosts:
    """Hosts ``a`` and ``b``: namespace names, veth names and addresses."""

    tag: str = field(default_factory=lambda: str(os.getpid() % 100_000))
    subnet: str = ''
    procs: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.ns = {'a': f'tla{self.tag}', 'b': f'tlb{self.tag}'}
        self.veth = {'a': f'tlva{self.tag}', 'b': f'tlvb{self.tag}'}
        self.subnet = self.subnet or f'10.231.{int(self.tag) % 250}'
        self.addr = {'a': f'{self.subnet}.1', 'b': f'{self.subnet}.2'}

    def create(self) -> TwoHosts:
        for host in 'ab':
            ip('netns', 'add', self.ns[host])
        ip('link', 'add', self.veth['a'], 'type', 'veth', 'peer', 'name', self.veth['b'])
        for host in 'ab':
            ip('link', 'set', self.veth[host], 'netns', self.ns[host])
            ip('-n', self.ns[host], 'addr', 'add', f'{self.addr[host]}/24', 'dev',
               self.veth[host])
            ip('-n', self.ns[host], 'link', 'set', 'lo', 'up')
            ip('-n', self.ns[host], 'link', 'set', self.veth[host], 'up')
        return self

    def link(self, up: bool) -> None:
        """Set host a's end of the veth up or down (the cable pulled, plugged)."""
        ip('-n', self.ns['a'], 'link', 'set', self.veth['a'], 'up' if up else 'down')

    def interfaces(self, host: str) -> list[str]:
        """The interface names in a host's namespace."""
        out = subprocess.run(['ip', '-n', self.ns[host], '-o', 'link'], capture_output=True,
                             text=True, check=True).stdout
        return sorted(line.split(':')[1].strip().split('@')[0] for line in out.splitlines())

    def routes(self, host: str) -> str:
        return subprocess.run(['ip', '-n', self.ns[host], 'route'], capture_output=True,
                              text=True, check=True).stdout

    def start(self, host: str, argv: list[str], log_path: str,
              env: dict | None = None) -> subprocess.Popen:
        """Start ``argv`` inside a host's namespace, output to ``log_path``."""
        with open(log_path, 'ab') as out:
            proc = subprocess.Popen(['ip', 'netns', 'exec', self.ns[host], *argv],
                                    stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=env,
                                    start_new_session=True)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        """End every process started here (by its own id, then its group), remove the
        namespaces (and with them the veth pair)."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 20.0
        for proc in self.procs:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        for host in 'ab':
            subprocess.run(['ip', 'netns', 'del', self.ns[host]], capture_output=True)
