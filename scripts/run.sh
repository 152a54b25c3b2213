#!/usr/bin/env bash
# Set up (a .venv in the checkout) and run the default scene: the paper's Table 1
# HDPE melt. Extra arguments go to `kernelbd run` (see `--help`).
source "$(dirname "$0")/env.sh"
exec .venv/bin/kernelbd run "$@"
