#!/usr/bin/env bash
# Create or update .venv/ at the repository root from the pinned requirements.lock, then
# install gaca_ros itself in editable mode. Idempotent: a second run is a no-op unless the
# lock or setup.py changed. Honours PYTHON (default python3; 3.11 or 3.12).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
python=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$python" -m venv .venv
fi
want=$(cat requirements.lock setup.py setup.cfg | sha256sum | cut -d' ' -f1)
have=$(cat .venv/.gaca-installed 2>/dev/null || true)
if [ "$want" != "$have" ]; then
    .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
    .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
    echo "$want" > .venv/.gaca-installed
fi
# The dashboard's browser test (test/test_operate_ros.py) drives Debian's chromium headless;
# install it where this runs as root with apt (CI, the developers' machines).
if ! command -v chromium >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        export DEBIAN_FRONTEND=noninteractive
        apt-get install -y -q chromium >/dev/null 2>&1 \
            || { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; }
    else
        echo "setup.sh: chromium is missing; the dashboard test needs it (apt-get install" \
            "chromium)" >&2
    fi
fi
