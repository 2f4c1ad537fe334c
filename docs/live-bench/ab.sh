#!/bin/bash
# Interleaved A/B of the bench's SDL window entry (show_window_<FPS>fps, each run in a child process on
# an Xvfb of its own, as `bench --only sdk` does): ROOT_A, ROOT_B, ROOT_A, ... ROUNDS times; one JSON
# line per run, prefixed A or B.  Read the lines with table.py.
#
#   docs/live-bench/ab.sh ROUNDS FPS ROOT_A ROOT_B > ab.txt     # ROOT_*: folders holding a colorglove/
#
# It runs from a temporary folder: "python -m" (the child process) puts the working folder first on the
# path, so run from a folder holding colorglove/ both sides would measure that one.
set -e
rounds=$1 fps=$2 a=$3 b=$4
python=${PYTHON:-python}
here=$(mktemp -d)
trap 'rm -rf "$here"' EXIT
cd "$here"
for r in $(seq 1 "$rounds"); do
  for side in A B; do
    root=$([ $side = A ] && echo "$a" || echo "$b")
    PYTHONPATH=$root "$python" -c "
import json
from colorglove.apps.sdk import live_bench
for name, entry in live_bench._display_child('$fps', 300, None, None).items():
    print(json.dumps(entry))" | sed "s/^/$side /"
  done
done
