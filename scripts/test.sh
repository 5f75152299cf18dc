#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite; it ends with pytest's pass count
# and duration, and the set-up's time beside it. Extra arguments go to pytest, except
# --beside-load: one more process keeps one core busy for the whole run (the suite must
# pass beside a busy core as it does alone). The tests run on every core (pytest-xdist,
# -n auto; TWOLINK_TEST_WORKERS=1 for one process); a test marked wallclock has at most
# one busy core beside it (test/wallclock.py).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
began=$(date +%s)
load=0
args=()
for arg in "$@"; do
  if [ "$arg" = --beside-load ]; then load=1; else args+=("$arg"); fi
done
bash "$root/scripts/setup.sh" test
cd "$root"
# shellcheck disable=SC1091
source scripts/env.sh
echo "test: ruff check (lint)"
ruff check --quiet src test benchmarks
echo "test: lint-imports (layer contracts in pyproject.toml)"
lint-imports --no-cache
# the firmware the tests load or run, built once here: built by the tests on first use,
# a worker waited for another's build (twolink_hardware.firmware.make locks the tree)
echo "test: building the firmware (host library, QEMU programs, the two board ports)"
make -s -C firmware host qemu build/mps2_an385/twolink.elf build/lpc1768/twolink.bin >/dev/null
if [ "$load" = 1 ]; then
  python3 -c 'while True: pass' &
  load_pid=$!
  trap 'kill "$load_pid" 2>/dev/null || true' EXIT
  export TWOLINK_BESIDE_LOAD=1          # test/wallclock.py: wallclock tests run alone
  echo "test: beside a busy core (pid $load_pid spins for the whole run)"
fi
export TWOLINK_SETUP_S=$(( $(date +%s) - began ))
workers="${TWOLINK_TEST_WORKERS:-auto}"
if [ "$workers" = 1 ]; then
  python -m pytest "${args[@]}"
else
  # --max-worker-restart=0: a worker that crashes (a segfault) fails its test and the run
  # ends; pytest-xdist 3.8.0 replacing a crashed worker under --dist loadgroup hangs
  # forever (pytest-dev/pytest-xdist#1323, #1327; fixed after 3.8.0, the newest here)
  python -m pytest -n "$workers" --dist loadgroup --max-worker-restart=0 "${args[@]}"
fi
