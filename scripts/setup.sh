#!/usr/bin/env bash
# Create .venv (if missing) and install rolecast into it, with its figures (the plot extra);
# more extras as arguments, e.g. dev.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
extras="[$(IFS=,; echo "plot${*:+,$*}")]"
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".${extras}"
# rerun's viewer and server send usage analytics (to tel.rerun.io) unless told not to: a run
# here talks to this machine (and the containers it made) only.
if [ -x .venv/bin/rerun ]; then
  .venv/bin/rerun analytics disable >/dev/null 2>&1 || true
fi
