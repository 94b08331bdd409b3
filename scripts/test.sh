#!/usr/bin/env bash
# Set up (if needed), type-check (scripts/typecheck.sh; OMIP_TYPECHECK=0 skips it) and run the
# test suite. Extra arguments go to pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/bootstrap.sh"
cd "$here"
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
if [ "${OMIP_TYPECHECK:-1}" != 0 ]; then
    bash "$here/scripts/typecheck.sh"
fi
# Tests run in parallel on every core (OMIP_TEST_WORKERS=0 runs them in this process).
exec .venv/bin/python -m pytest -n "${OMIP_TEST_WORKERS:-auto}" "$@"
