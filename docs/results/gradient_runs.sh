#!/bin/bash
# The optimiser experiment of docs/results.md, "Gradients against DE" (50 trials, seed 0):
# agent-by-agent and nbo-agent-by-agent with planner.optimizer = "de" (the scenario as built
# in), "gradient" and "de+gradient" on parking and forest.
set -e
S=docs/results/scenarios
R=${RUNS:-runs/gradient}
mkdir -p $R
run() { python -m jaxmtt run --scenario "$1" --policy "$2" --trials 50 --seed 0 --workers 2 --quiet --out "$3"; }
P=base,agent-by-agent,nbo-agent-by-agent
G=agent-by-agent,nbo-agent-by-agent
for sc in parking forest; do
  run $sc $P $R/$sc
  run $S/$sc-gradient.toml $G $R/$sc-gradient
  run $S/$sc-de-gradient.toml $G $R/$sc-de-gradient
done
for d in $R/*/; do python -m jaxmtt report "$d" > /dev/null; done
