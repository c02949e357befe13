#!/usr/bin/env bash
# Set up everything the test suite needs on a fresh Debian machine, then run it.
# Usage: bash scripts/test.sh [pytest args...]   (from any directory)
set -euo pipefail
cd "$(dirname "$0")/.."
APT_PACKAGES=$(grep -v '^\s*#' .ci/apt-packages.txt | xargs || true)
if [ -n "$APT_PACKAGES" ] && command -v apt-get >/dev/null; then
  missing=$(for p in $APT_PACKAGES; do dpkg -s "$p" >/dev/null 2>&1 || echo "$p"; done)
  if [ -n "$missing" ]; then
    SUDO=$([ "$(id -u)" = 0 ] && echo "" || echo sudo)
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing
  fi
fi
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
# the package registries are reached over a flaky network: retry whole installs
retry() { for i in 1 2 3; do "$@" && return 0; echo "retrying ($i): $*" >&2; sleep $((i * 10)); done; return 1; }
retry .venv/bin/pip install -q --retries 10 --upgrade pip
retry .venv/bin/pip install -q --retries 10 -e '.[serve,train,sim,robot,cluster,voice,dev]'
.venv/bin/python -m robot.ros_env   # lets the venv see Debian's rospy (ROS 1) for the robot tests
.venv/bin/ruff check .
exec .venv/bin/python -m pytest "$@"
