"""Exit 0 when a peer's file (reference/<algo>-<peer>/<dataset>-s<seed>.jsonl) is complete: its last
evaluation is at its header's steps; 1 otherwise. Used by commit_finished.sh and commit_progress.sh."""
import json
import sys

rows = [json.loads(x) for x in open(sys.argv[1]) if x.strip()]
sys.exit(0 if len(rows) > 1 and rows[-1].get("step") == rows[0].get("steps") else 1)
