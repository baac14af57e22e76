#!/usr/bin/env bash
# The README's test command: configure the `ci` preset, build everything, run
# the quick tier of the test suite (tests labelled "slow" are excluded; run
# them with `ctest --preset release`).
set -euo pipefail
cd "$(dirname "$0")/.."
source ci/env.sh
cmake --preset ci
cmake --build --preset ci -j "$(nproc)"
ctest --preset ci -j "$(nproc)"
