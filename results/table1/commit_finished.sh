#!/bin/bash
# Commit the finished runs of the Table-1 experiment (directories with final.json), leaving other
# staged changes alone. Checkpoints are kept only where a figure reads them (Q-DOT on
# medium-replay, seed 0: the transport figure); unfinished runs are left to the sweep.
cd "$(dirname "$0")/../.."
paths=()
for f in $(find results/table1/runs results/table1/alpha results/table1/clip -name final.json 2>/dev/null | sort); do
  d=$(dirname "$f")
  if ! git ls-files --error-unmatch "$d/final.json" >/dev/null 2>&1; then
    case "$d" in
      results/table1/runs/qdot/*-medium-replay-v5/default/s0) git add -f "$d/checkpoint.msgpack"; paths+=("$d/checkpoint.msgpack") ;;
      # IQL's collapse on walker2d-medium-expert, read by results/table1/probe_walker2d_me.py
      results/table1/runs/iql/walker2d-medium-expert-v5/default/s2) git add -f "$d/checkpoint.msgpack"; paths+=("$d/checkpoint.msgpack") ;;
      *) rm -f "$d/checkpoint.msgpack" ;;
    esac
    for x in "$d"/*; do paths+=("$x"); done
  fi
done
[ ${#paths[@]} -eq 0 ] && { echo "nothing new"; exit 0; }
git add -f "${paths[@]}"
git commit -q -m "Table-1 runs: $(printf '%s\n' "${paths[@]}" | grep final.json | sed 's|results/table1/runs/||; s|/default/|:|; s|/final.json||' | tr '\n' ' ')(results/table1/run.sh)" -- "${paths[@]}" && git log --oneline | head -1
