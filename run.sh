#!/usr/bin/env bash
# The main job: set up (first time), build the FMUs if needed, run an experiment
# (default belt-sigmoid) with its figures, and say where the results are.
#   ./run.sh                       # belt-sigmoid
#   ./run.sh belt-pulse --set BeltDrive.m_load=10
set -euo pipefail
cd "$(dirname "$0")"
py=$(scripts/setup.sh | tail -n 1)
experiment=${1:-belt-sigmoid}
shift || true
exec "$py" -m cosim.cli run "$experiment" --plot "$@"
