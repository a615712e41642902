#!/usr/bin/env bash
# The tests: set up (first time), build every FMU from the current sources, run pytest.
set -euo pipefail
cd "$(dirname "$0")"
py=$(scripts/setup.sh | tail -n 1)
echo "building the FMUs" >&2
"$py" -m cosim.cli build >/dev/null
exec "$py" -m pytest -q -p no:cacheprovider "$@"
