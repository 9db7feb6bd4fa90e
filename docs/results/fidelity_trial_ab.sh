#!/bin/bash
# Closed-loop trial time of parking-tracker (agent-by-agent, 3 trials, 1 worker) at an earlier
# commit and at the working tree, alternated twice on the same machine (docs/results.md, "Cost"
# under "Association inside the plan"): bash docs/results/fidelity_trial_ab.sh <commit>
set -e
OLD=${1:?an earlier commit}
ROOT=$(git rev-parse --show-toplevel)
TMP=$(mktemp -d)
git -C "$ROOT" worktree add -q "$TMP/old" "$OLD"
trap 'git -C "$ROOT" worktree remove --force "$TMP/old"; rm -rf "$TMP"' EXIT
for i in 1 2; do
  for v in old new; do
    if [ $v = old ]; then W=$TMP/old; else W=$ROOT; fi
    rm -rf "$TMP/out_$v"
    (cd "$W" && PYTHONPATH="$W" JAXMTT_CACHE_DIR="$TMP/cache_$v" python -m jaxmtt run \
      --scenario docs/results/scenarios/parking-tracker.toml --policy agent-by-agent --trials 3 \
      --seed 0 --workers 1 --quiet --out "$TMP/out_$v" > /dev/null)
    python -c "import json,sys; a=json.load(open(sys.argv[2]))['policies']['agent-by-agent']; print(sys.argv[1], 'trial s (median):', round(a['trial_s_median'], 2))" $v "$TMP/out_$v/summary.json"
  done
done
