#!/usr/bin/env bash
# Sets up a fresh machine for capaman-sim: installs the package (editable, so that it finds
# models/capaman.xml in this checkout) with its test dependencies, and puts `capaman` on PATH.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore -e ".[test]"
# pyenv installs console scripts behind shims that must be regenerated
if command -v pyenv >/dev/null 2>&1; then pyenv rehash; fi
