#!/usr/bin/env bash
# Sets up .venv with the test dependencies and runs the test suite.
# ecospy (an independent FMI master used in the interoperability tests) needs
# the system library libtbb; as root on Debian/Ubuntu it is installed here.
set -euo pipefail
cd "$(dirname "$0")"
if ! ldconfig -p 2>/dev/null | grep -q 'libtbb\.so\.12'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libtbb12 >/dev/null
  else
    echo "warning: libtbb12 is missing (needed by ecospy); install it, e.g. 'sudo apt-get install libtbb12'" >&2
  fi
fi
source .ci/setup requirements-test.txt
exec .venv/bin/python -m pytest -q "$@"
