#!/usr/bin/env bash
# Install (if needed) and run the whole test suite. Extra arguments go to pytest.
#
# Without a selection of its own (-k, -m, a path), the suite runs in two phases: the pure
# computations on every core (pytest-xdist), then everything that must run alone -- DDS, the
# browser, the faults suite, timings (test/conftest.py lists which is which).  The exit code is
# the first phase's failure, else the second's: failures (1) and "no tests ran" (5) both fail.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export MPLBACKEND=Agg
for arg in "$@"; do
  case "$arg" in
    -k|-k*|-m|-m*|-n|-n*|--numprocesses*|test*|*.py|*::*) exec .venv/bin/python -m pytest test "$@" ;;
  esac
done
workers=$(nproc 2>/dev/null || echo 2)
status=0
echo "== phase 1 of 2: the pure computations, on $workers workers (pytest -m 'not serial' -n $workers)"
.venv/bin/python -m pytest test -m "not serial" -n "$workers" "$@" || status=$?
echo "== phase 2 of 2: DDS, the browser, the faults suite and timings, alone (pytest -m serial)"
.venv/bin/python -m pytest test -m serial -p no:xdist "$@" || { rc=$?; [ "$status" -ne 0 ] || status=$rc; }
exit "$status"
