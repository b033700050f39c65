#!/usr/bin/env bash
# Commit the finished runs of the Table-1 experiment (directories with final.json). Checkpoints are
# kept only where a figure reads them (Q-DOT on medium-replay, seed 0: the transport figure);
# unfinished runs are left alone (the sweep resumes them).
set -eu
cd "$(dirname "$0")/../.."
added=0
for f in $(find results/table1/runs results/table1/alpha -name final.json 2>/dev/null | sort); do
  d=$(dirname "$f")
  case "$d" in
    results/table1/runs/qdot/*-medium-replay-v5/default/s0) git add -f "$d/checkpoint.msgpack" ;;
    *) rm -f "$d/checkpoint.msgpack" ;;
  esac
  git add "$d"
  added=$((added + 1))
done
echo "$added finished runs staged"
