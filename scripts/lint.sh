#!/usr/bin/env bash
# The static checks, configured in pyproject.toml: ruff's lint rules, ruff's formatting (checked,
# never applied here) and mypy on the packages it covers ([tool.mypy] files). Run from anywhere:
#   bash scripts/lint.sh
# `ruff check --fix` and `ruff format` apply what the first two report.
set -euo pipefail
cd "$(dirname "$0")/.."
status=0
python3 -m ruff check . || status=1
python3 -m ruff format --check . || status=1
python3 -m mypy || status=1
exit $status
