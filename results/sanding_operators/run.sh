#!/bin/sh
# What the session's measures see of the operator (RESULTS.md): the sessions of
# scenes/sanding_study.ron's ten participants under three kinds of simulated participant —
# Good (the study's simulated operator), Careless (random inputs of either sign, whatever is under
# the tool) and Absent (no input) — then `fleet compare` sets them against each other, paired by
# participant (the same workpieces, conditions and order), and gives each one's paired test of
# parallel − serial (study.md, study.json).
set -e
FLEET=${FLEET:-fleet}
cd "$(dirname "$0")/../.."
for kind in Good Careless Absent; do
  for p in 0 1 2 3 4 5 6 7 8 9; do
    $FLEET schedule scenes/sanding_study.ron --participant $p --force --quiet \
      --set protocol.simulated_participant=$kind --out "results/sanding_operators/$kind/p$p"
  done
done
$FLEET compare results/sanding_operators/Good results/sanding_operators/Careless results/sanding_operators/Absent \
  --out results/sanding_operators --force
