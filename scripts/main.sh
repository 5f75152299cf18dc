#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the main job on its defaults.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh" runtime
cd "$root"
# shellcheck disable=SC1091
source scripts/env.sh
twolink experiment paper --out results/paper
