#!/usr/bin/env bash
# One-time set-up on a fresh machine, safe to re-run: a virtual environment in .venv with the
# project installed editable and everything the tests, the evaluation and training need.
# torch is pinned to the CPU build that lies on this project's machines; it must be installed
# before stable-baselines3, or pip resolves SB3's torch range to a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
stamp=.venv/.orbit-env-setup
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet "torch==2.13.0"
    .venv/bin/python -m pip install --quiet -e ".[baselines,rl,dev,fast,scale,zoo]"
    touch "$stamp"
fi
