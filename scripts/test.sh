#!/usr/bin/env bash
# Set up and run every check: lint, types, and the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh dev
# docker-compose (Debian's 1.29, which needs no engine) validates docker-compose.yml in the tests.
if ! command -v docker-compose >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 \
    && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker-compose) \
    >/dev/null 2>&1 || echo "error: could not install docker-compose (apt-get)" >&2
fi
# openssl makes a secured team's keys (rolecast team keys; tests/test_secure_team.py).
if ! command -v openssl >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 \
    && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq openssl) \
    >/dev/null 2>&1 || echo "error: could not install openssl (apt-get)" >&2
fi
# The browser check (tests/test_snapshot.py): Debian's Chromium and playwright-core from npm,
# into tools/browser/node_modules; playwright never downloads a browser of its own.
if [ ! -x /usr/bin/chromium ] && command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) \
    >/dev/null 2>&1 || echo "error: could not install chromium (apt-get)" >&2
fi
if ! command -v npm >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 \
    && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm) \
    >/dev/null 2>&1 || echo "error: could not install nodejs and npm (apt-get)" >&2
fi
if [ ! -d tools/browser/node_modules/playwright-core ] && command -v npm >/dev/null 2>&1; then
  (cd tools/browser && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund -s) \
    >/dev/null 2>&1 || echo "error: could not install playwright-core (npm)" >&2
fi
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
exec .venv/bin/pytest "$@"
