#!/bin/sh
# Run a semihosted test program for mps2-an385 in QEMU: its printf reaches stdout and its
# exit status is QEMU's. usage: run.sh [--icount] PROGRAM.elf [ARG...]
# --icount: one instruction takes one ns of virtual time (-icount shift=0), so SysTick
# (25 MHz processor clock) counts instructions, 40 a tick.
icount=
if [ "$1" = --icount ]; then icount="-icount shift=0"; shift; fi
elf=$1; shift
semi="enable=on,target=native,arg=$elf"
for a in "$@"; do semi="$semi,arg=$a"; done
# shellcheck disable=SC2086
exec qemu-system-arm -M mps2-an385 -nographic -monitor none -serial none $icount \
    -semihosting-config "$semi" -kernel "$elf"
