#!/usr/bin/env bash
# Build a Debian bookworm image with Python 3.11 from Debian's own packages (mmdebstrap) and
# import it into the local Docker engine, for machines that reach no image registry:
#   scripts/docker-base.sh [TAG]          (default rolecast-base:bookworm)
#   docker build --build-arg BASE=rolecast-base:bookworm -t rolecast .
# Needs root (or a user in the docker group) and mmdebstrap (apt-get install mmdebstrap; this
# script installs it when run as root on Debian). The host's own local CAs
# (/usr/local/share/ca-certificates, e.g. a proxy's) are trusted in the image as on the host.
set -euo pipefail
TAG=${1:-rolecast-base:bookworm}
if ! command -v mmdebstrap >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mmdebstrap >/dev/null
  else
    echo "error: mmdebstrap is not installed (apt-get install mmdebstrap)" >&2
    exit 2
  fi
fi
if ! docker info >/dev/null 2>&1; then
  echo "error: no Docker engine answers (start dockerd, as root)" >&2
  exit 2
fi
log=$(mktemp)
trap 'rm -f "$log"' EXIT
if ! mmdebstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
    --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-exclude=/usr/share/man/*' \
    --dpkgopt='path-exclude=/usr/share/locale/*' \
    --customize-hook='copy-in /usr/local/share/ca-certificates /usr/local/share' \
    --customize-hook='chroot "$1" update-ca-certificates' \
    bookworm - 2>"$log" \
    | docker import -c 'CMD ["python3"]' - "$TAG" >/dev/null; then
  echo "error: could not build $TAG: $(tail -n 1 "$log")" >&2
  exit 1
fi
echo "$TAG: $(docker image inspect -f '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1/1e6}')"
