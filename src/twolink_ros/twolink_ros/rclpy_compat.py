"""Every use of rclpy internals in one place, each with a test that fails loudly when an
rclpy release changes it (``test/test_rclpy_compat.py``).

* :data:`RCLError`: what rclpy 7 raises (instead of ExternalShutdownException) when a
  signal shuts the context down while an executor waits.
* :func:`parameter_overrides`: the parameters a node was given (file and ``-p``), which
  rclpy keeps in the private ``Node._parameter_overrides``; needed to refuse unknown
  names, which rclpy itself silently ignores.
* :func:`take_waiting`: takes the messages still waiting in a subscription's reader
  through ``Subscription.handle.take_message`` (what rclpy's executors call). Needed
  because the EventsExecutor takes exactly as many messages as rmw_fastrtps reported
  events, and under load Fast DDS reports fewer events than samples: the rest would wait
  in the reader until the next message (in lockstep, never). Measured here: thousands of
  messages left behind in a 5 s recorded run, stalling the plant for seconds.
  :func:`take_waiting_received` also gives each message's reception time (the message
  info's ``received_timestamp``), for readers that are taken in batches, not at arrival.
* :func:`raised_in_take`: whether an exception out of ``spin_once`` came from rclpy taking
  a message (a flood can make rclpy 7's take raise ``RuntimeError: Unable to convert
  call argument '0' to Python object``) rather than from a callback of ours.
"""
from __future__ import annotations

from collections.abc import Iterator
from types import TracebackType
from typing import Any

from rclpy._rclpy_pybind11 import RCLError  # noqa: F401  (re-exported)

#: Frame of rclpy's SingleThreadedExecutor that takes a message.
TAKE_FRAME = '_take_subscription'


def parameter_overrides(node) -> dict[str, Any]:
    """Parameter overrides of ``node`` (name -> rclpy Parameter)."""
    return dict(getattr(node, '_parameter_overrides', {}) or {})


def take_waiting(subscription) -> Iterator[Any]:
    """Every message waiting in ``subscription``'s reader now (messages or raw bytes, as
    the subscription was made), oldest first."""
    for message, _received_ns in take_waiting_received(subscription):
        yield message


def take_waiting_received(subscription) -> Iterator[tuple[Any, int]]:
    """:func:`take_waiting` with each message's reception time: when the middleware
    received it (``received_timestamp`` of rclpy's message info, the system clock's ns),
    not when it was taken."""
    handle = subscription.handle
    while True:
        with handle:
            got = handle.take_message(subscription.msg_type, subscription.raw)
        if got is None:
            return
        yield got[0], got[1]['received_timestamp']


def _frames(tb: TracebackType | None) -> Iterator[TracebackType]:
    while tb is not None:
        yield tb
        tb = tb.tb_next


def raised_in_take(err: BaseException, spin_frame: str) -> bool:
    """Whether ``err``, caught in the function named ``spin_frame`` around
    ``executor.spin_once()``, was raised by rclpy taking a message, not by a callback.

    SingleThreadedExecutor takes in :data:`TAKE_FRAME`; the EventsExecutor takes in C++,
    so an error from its take has no Python frame below ``spin_once`` at all, while an
    error from a callback always has the callback's own frames there.
    """
    names = [tb.tb_frame.f_code.co_name for tb in _frames(err.__traceback__)]
    if TAKE_FRAME in names:
        return True
    return spin_frame in names and names.index(spin_frame) == len(names) - 1
