#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite. Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh" test
cd "$root"
# shellcheck disable=SC1091
source scripts/env.sh
echo "test: ruff check (lint)"
ruff check --quiet src test benchmarks
exec python -m pytest "$@"
