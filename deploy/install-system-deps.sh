#!/usr/bin/env bash
# Installs the Debian packages that the browser tests need (chromium, chromium-driver) and the
# network-namespace tests need (iproute2) when they are missing and we are root; otherwise says why
# those tests will be skipped. Never fails the build.
set -u
if command -v chromium >/dev/null 2>&1 && command -v ip >/dev/null 2>&1; then exit 0; fi
if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "chromium or iproute2 missing and cannot install them here: browser / netns tests will be skipped" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null 2>&1 || true
apt-get install -y -qq chromium chromium-driver iproute2 >/dev/null 2>&1 \
  || echo "apt-get install chromium failed: browser tests will be skipped" >&2
exit 0
