"""The real arm's side of twolink: the firmware core on the host, the virtual MCU, the
serial link."""
