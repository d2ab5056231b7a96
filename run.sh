#!/usr/bin/env bash
# Sets up .venv and runs the main job: the reference study through the FMUs.
# Extra arguments go to `python -m master reproduce` (default output: results/).
set -euo pipefail
cd "$(dirname "$0")"
bash .ci/system-packages
source .ci/setup requirements.txt
if [ "$#" -eq 0 ]; then set -- -o results; fi
exec .venv/bin/python -m master reproduce "$@"
