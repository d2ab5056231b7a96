#!/usr/bin/env bash
# Sets up .venv with the test dependencies and runs the test suite.
# ecospy (an independent FMI master used in the interoperability tests) needs
# the system library libtbb, and build.py needs a C compiler for the FMUs'
# status shim; as root on Debian/Ubuntu they are installed here.
set -euo pipefail
cd "$(dirname "$0")"
bash .ci/system-packages libtbb12
source .ci/setup requirements-test.txt
exec .venv/bin/python -m pytest -q "$@"
