#!/usr/bin/env bash
# Wait until the grasp service on 127.0.0.1:HTTP_PORT is ready (models loaded and warm: /v2/health/ready), at most
# TIMEOUT_S seconds (default 180); exit 1 if it is not.  Used by the scripts that start a service and then a robot.
# Usage: bash scripts/wait_ready.sh HTTP_PORT [TIMEOUT_S]
set -euo pipefail
PY=${PYTHON:-python3}  # any Python 3: the check uses the standard library only
port=$1 timeout=${2:-180}
for _ in $(seq "$timeout"); do
  "$PY" -c "import urllib.request as u; u.urlopen('http://127.0.0.1:$port/v2/health/ready', timeout=2)" \
      2> /dev/null && exit 0
  sleep 1
done
echo "the service on port $port was not ready in $timeout s" >&2
exit 1
