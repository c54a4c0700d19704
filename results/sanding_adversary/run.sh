#!/bin/sh
# The adversary study of RESULTS.md: N = 2, 3, 4 robots, M = 1, 2 operators, 60 learning rounds
# and 1,000 attacked executions each. Paired N = 2, M = 1 runs the paper's strategy and sampler;
# the others the clock strategy with the sequencing sampler.
set -e
FLEET=${FLEET:-fleet}
cd "$(dirname "$0")/../.."
for nm in 2-1 2-2 3-1 3-2 4-1 4-2; do
  n=${nm%-*}; m=${nm#*-}
  sampler=sequencing; [ "$nm" = 2-1 ] && sampler=anytime
  $FLEET schedule scenes/sanding_adversary.ron --quiet --force --out "results/sanding_adversary/N$n-M$m" \
    --set study.team.robots=$n --set study.team.operators=$m --set study.executions=$((60 * n)) \
    --set study.adversary_rounds=$((1000 / n)) --set "study.sampler=\"$sampler\""
done
# Operators who need 2 s (20 steps) to move between robots.
$FLEET schedule scenes/sanding_adversary.ron --quiet --force --out results/sanding_adversary/N3-M2-switch20 \
  --set study.team.robots=3 --set study.team.operators=2 --set study.team.switch_time=20 \
  --set study.executions=180 --set study.adversary_rounds=333 --set 'study.sampler="sequencing"'
# The clock strategy for the paper's two robots and one operator: what its compositional check costs.
$FLEET schedule scenes/sanding_adversary.ron --quiet --force --out results/sanding_adversary/N2-M1-clock \
  --set study.team.coordination=Clock --set study.adversary_rounds=500 --set 'study.sampler="sequencing"'
