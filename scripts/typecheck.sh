#!/usr/bin/env bash
# Type-check the estimator with mypy (settings in pyproject.toml): omip_py.pipeline,
# omip_py.estimator, omip_py.levels and omip_py.models. levels/ and models/ install as
# omip_py.levels and omip_py.models, so mypy reads them through a tree of links laid out as
# installed (.venv/mypy-tree). Extra arguments go to mypy.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
tree="$here/.venv/mypy-tree"
rm -rf "$tree"
mkdir -p "$tree/omip_py"
for f in "$here"/omip_py/*; do
    ln -s "$f" "$tree/omip_py/$(basename "$f")"
done
ln -s "$here/levels" "$tree/omip_py/levels"
ln -s "$here/models" "$tree/omip_py/models"
cd "$tree"
exec "$here/.venv/bin/python" -m mypy --config-file "$here/pyproject.toml" \
    --cache-dir "$here/.venv/mypy-cache" \
    -p omip_py.pipeline -p omip_py.estimator -p omip_py.levels -p omip_py.models "$@"
