#!/usr/bin/env bash
# Install parrbsm with its test dependencies into .venv (from pyproject.toml) and run the tests.
# MPI comes from the mpich wheel, so no system MPI is needed; the MPI tests use .venv/bin/mpirun.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
exec .venv/bin/python -m pytest -q "$@"
