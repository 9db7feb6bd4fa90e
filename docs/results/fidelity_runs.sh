#!/bin/bash
# The fidelity experiment of docs/results.md, "Association inside the plan" (50 trials, seed 0).
set -e
S=docs/results/scenarios
R=${RUNS:-runs/fidelity}
mkdir -p $R
run() { python -m jaxmtt run --scenario "$1" --policy "$2" --trials 50 --seed 0 --workers 2 --quiet --out "$3"; }
run parking base,greedy,agent-by-agent,nbo-agent-by-agent $R/parking
run $S/parking-clutter.toml base,greedy,agent-by-agent,nbo-agent-by-agent $R/parking-clutter
run $S/crossing.toml base,greedy,agent-by-agent,nbo-agent-by-agent $R/crossing
run $S/parking-tracker.toml agent-by-agent,nbo-agent-by-agent $R/parking-tracker
run $S/parking-clutter-tracker.toml agent-by-agent,nbo-agent-by-agent $R/parking-clutter-tracker
run $S/crossing-tracker.toml agent-by-agent,nbo-agent-by-agent $R/crossing-tracker
for d in $R/*/; do python -m jaxmtt report "$d" > /dev/null; done
