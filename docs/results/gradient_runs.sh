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
# The swarm (20 trials; 10-30 min per directory on the 2-core CPU): agent-by-agent with each
# optimiser (SWARM=1 bash docs/results/gradient_runs.sh).
if [ -n "$SWARM" ]; then
  run20() { python -m jaxmtt run --scenario "$1" --policy agent-by-agent --trials 20 --seed 0 --workers 2 --quiet --out "$2"; }
  run20 swarm $R/swarm
  run20 $S/swarm-gradient.toml $R/swarm-gradient
  run20 $S/swarm-de-gradient.toml $R/swarm-de-gradient
  for d in $R/swarm*/; do python -m jaxmtt report "$d" > /dev/null; done
fi
