#!/bin/bash
# Commit the unfinished runs of Table 1 on the D4RL-matched data as they stand, checkpoint included,
# so that a session on a fresh machine (a new checkout holds only what was committed) resumes them
# instead of starting again: a run directory under runs/, runs_1m/, alpha/ or rewards/ with checkpoint.msgpack
# and no final.json, and a peer's incomplete file (reference/<algo>-<peer>/<dataset>-s<seed>.jsonl)
# with its <file>.ckpt. Both resume bit-identically from what is committed (the sweep resumes a run
# from its checkpoint, d3rlpy_scores.py a peer from its .ckpt); lines written after the checkpoint
# are written again on resume. commit_finished.sh later removes a finished run's checkpoint (and a
# finished peer's .ckpt) from git. Run it while the sweeps are paused (kill -STOP) or stopped, so
# that no checkpoint is half written. Finished runs are left to commit_finished.sh.
cd "$(dirname "$0")/../.."
R=results/table1_d4rl
paths=()
names=()
for c in $(find $R/runs $R/runs_1m $R/alpha $R/rewards -name checkpoint.msgpack 2>/dev/null | sort); do
  d=$(dirname "$c")
  [ -e "$d/final.json" ] && continue
  for x in "$d"/*; do paths+=("$x"); done
  step=$(tail -n 1 "$d/evaluations.jsonl" 2>/dev/null | python3 -c 'import json,sys; print(json.loads(sys.stdin.read() or "{}").get("step", 0))' 2>/dev/null)
  names+=("${d#$R/}@${step:-0}")
done
for k in $(find $R/reference -name '*.jsonl.ckpt' 2>/dev/null | sort); do
  f=${k%.ckpt}
  [ -f "$f" ] || continue
  python3 "$R/peer_complete.py" "$f" && continue  # complete: left to commit_finished.sh
  paths+=("$f" "$k")
  names+=("${f#$R/reference/}@$(tail -n 1 "$f" | python3 -c 'import json,sys; print(json.loads(sys.stdin.read()).get("step", 0))' 2>/dev/null)")
done
# the data pins (data_pins.py: which file each dataset's row trains on) go with the runs they pin
if [ -e "$R/data_pins.json" ]; then
  if ! git ls-files --error-unmatch "$R/data_pins.json" >/dev/null 2>&1 || ! git diff --quiet -- "$R/data_pins.json"; then
    paths+=("$R/data_pins.json")
  fi
fi
[ ${#paths[@]} -eq 0 ] && { echo "nothing in progress"; exit 0; }
git add -f "${paths[@]}"
if git diff --cached --quiet -- "${paths[@]}"; then echo "nothing new in progress"; exit 0; fi
git commit -q -m "Table 1 on the D4RL-matched data, runs in progress (resumable from the committed checkpoints): $(printf '%s ' "${names[@]}" | sed 's|/default/|:|g')(results/table1_d4rl/run.sh)" -- "${paths[@]}" && git log --oneline | head -1
