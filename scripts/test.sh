#!/usr/bin/env bash
# Install parrbsm with its test dependencies into .venv (from pyproject.toml) and YADE (Debian
# package, for the cross-check tests), then run the tests (given arguments: pytest's, in one run).
# MPI comes from the mpich wheel, so no system MPI is needed; the MPI tests use .venv/bin/mpirun
# (YADE brings Debian's Open MPI, whose /usr/bin/mpirun must not launch parrbsm).
# PARRBSM_NO_YADE=1 skips the YADE install; its tests are then skipped with the reason printed.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v yade >/dev/null 2>&1 && [ -z "${PARRBSM_NO_YADE:-}" ]; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    apt-get update -q
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q yade >/dev/null
  elif command -v apt-get >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    sudo apt-get update -q
    sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -q yade >/dev/null
  else
    echo "scripts/test.sh: yade is not installed and apt-get needs root here: the YADE tests will be skipped" >&2
  fi
fi
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q "$@"
fi
# the single-process tests on every core (pytest-xdist), then the MPI ones (marked mpi) alone:
# each launches 2 to 6 ranks, which must not share the cores with other tests
.venv/bin/python -m pytest -q -n auto -m "not mpi"
exec .venv/bin/python -m pytest -q -m mpi
