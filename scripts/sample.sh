#!/usr/bin/env bash
# Set up (if needed) and run omip-py on the sample recording bundled in data/.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/bootstrap.sh"
exec "$here/.venv/bin/omip-py" run "$@"
