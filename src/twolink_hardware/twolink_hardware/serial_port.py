"""The serial port of the driver bridge, with pyserial: a device path or a pyserial URL,
non-blocking reads that tell an unplugged device (an empty read after select, or an
error) from a quiet one."""
from __future__ import annotations

import select

import serial


class Unplugged(Exception):
    """The device went away (the caller reconnects)."""


class SerialPort:
    """Open, read what is there, write; :class:`Unplugged` when the device is gone."""

    def __init__(self, url: str, baudrate: int = 921600) -> None:
        self.url = url
        try:
            self._port = serial.serial_for_url(url, baudrate=baudrate, timeout=0,
                                               write_timeout=0.05, exclusive=False)
        except (serial.SerialException, OSError, ValueError) as err:
            raise Unplugged(f'{url}: {err}') from None
        self._fd = getattr(self._port, 'fd', None)

    def read(self, wait_s: float) -> bytes:
        """Bytes available within ``wait_s`` (b'' if none)."""
        try:
            if self._fd is not None:
                if not select.select([self._fd], [], [], wait_s)[0]:
                    return b''
                data = self._port.read(4096)
                if not data:
                    raise Unplugged(f'{self.url}: readable but no data (unplugged)')
                return data
            return self._port.read(max(1, self._port.in_waiting))
        except (serial.SerialException, OSError) as err:
            raise Unplugged(f'{self.url}: {err}') from None

    def write(self, data: bytes) -> None:
        if not data:
            return
        try:
            self._port.write(data)
        except serial.SerialTimeoutException:
            pass                                  # a full buffer drops the frame
        except (serial.SerialException, OSError) as err:
            raise Unplugged(f'{self.url}: {err}') from None

    def close(self) -> None:
        try:
            self._port.close()
        except (serial.SerialException, OSError):
            pass
