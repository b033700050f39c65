#!/bin/bash
# Commit the finished runs of Table 1 on the D4RL-matched data (directories with final.json under
# runs/, runs_1m/, alpha/ and rewards/), leaving other staged changes alone (the commit names its paths).
# Checkpoints are kept only where a figure reads them: Q-DOT on the medium-replay datasets, seed 0
# (transport.png); the others are deleted once their run has finished (final.json: the sweep skips
# it). Unfinished runs stay out of git (.gitignore here) and are left to the sweep, unless
# commit_progress.sh committed them with their checkpoint; such a checkpoint, once deleted here, is
# removed from git in the same commit. A peer's file
# (reference/<algo>-<peer>/<dataset>-s<seed>.jsonl) is committed once its last evaluation is at its
# header's steps; its checkpoint (<file>.ckpt, committed only by commit_progress.sh) is then deleted.
cd "$(dirname "$0")/../.."
R=results/table1_d4rl
paths=()
# drop CKPT: delete it, and, when git tracks it (commit_progress.sh), record its removal in the commit
drop() {
  rm -f "$1"
  if git ls-files --error-unmatch "$1" >/dev/null 2>&1; then git rm -q --cached "$1"; paths+=("$1"); fi
}
for f in $(find $R/runs $R/runs_1m $R/alpha $R/rewards -name final.json 2>/dev/null | sort); do
  d=$(dirname "$f")
  if ! git ls-files --error-unmatch "$d/final.json" >/dev/null 2>&1; then
    case "$d" in
      $R/runs/qdot/*-medium-replay-d4rl-v5/default/s0) [ -e "$d/checkpoint.msgpack" ] && paths+=("$d/checkpoint.msgpack") ;;
      *) drop "$d/checkpoint.msgpack" ;;
    esac
    for x in "$d"/*; do [ "$x" = "$d/checkpoint.msgpack" ] || paths+=("$x"); done
  fi
done
for f in $(find $R/reference -name '*.jsonl' 2>/dev/null | sort); do
  # committed already, and not since continued (a file commit_progress.sh committed in progress is
  # taken up again once it has grown)
  git ls-files --error-unmatch "$f" >/dev/null 2>&1 && git diff --quiet -- "$f" \
    && ! git ls-files --error-unmatch "$f.ckpt" >/dev/null 2>&1 && continue
  python3 "$R/peer_complete.py" "$f" || continue
  drop "$f.ckpt"
  paths+=("$f")
done
# the data pins (data_pins.py: which file each dataset's row trains on) go with the runs they pin
if [ -e "$R/data_pins.json" ]; then
  if ! git ls-files --error-unmatch "$R/data_pins.json" >/dev/null 2>&1 || ! git diff --quiet -- "$R/data_pins.json"; then
    paths+=("$R/data_pins.json")
  fi
fi
[ ${#paths[@]} -eq 0 ] && { echo "nothing new"; exit 0; }
add=()
for x in "${paths[@]}"; do [ -e "$x" ] && add+=("$x"); done
git add -f "${add[@]}"
git commit -q -m "Table 1 on the D4RL-matched data, finished runs: $(printf '%s\n' "${paths[@]}" | grep -E 'final.json$|[.]jsonl$' | grep -v '/evaluations.jsonl$\|/metrics.jsonl$' | sed "s|$R/||; s|/default/|:|; s|/final.json||" | tr '\n' ' ')(results/table1_d4rl/run.sh)" -- "${paths[@]}" && git log --oneline | head -1
