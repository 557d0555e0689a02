#!/usr/bin/env bash
# Set up when needed, then run the whole test suite, two test files side by side (each
# test on its own ROS domain: tests/support/rosenv.py). Extra arguments go to pytest and
# win: -n 0 runs one test at a time. The fast subset (unit tests, no DDS):
#   scripts/test.sh -m "not ros and not slow"
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
cd "$root"
# pytest keeps the test modules it rewrote (its assertion messages) only where Python may
# write bytecode: with PYTHONDONTWRITEBYTECODE set (this machine's environment, and CI's)
# each worker rewrote every module again, 11 s of collection against 6 s once kept
# (tests/unit, 2026-12-25). __pycache__ is ignored by git.
export PYTHONDONTWRITEBYTECODE=
exec python -m pytest -n "${ETOC_TEST_WORKERS:-2}" --dist loadfile "$@"
