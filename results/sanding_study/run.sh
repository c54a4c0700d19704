#!/bin/sh
# The pilot study of RESULTS.md with ten simulated participants: each runs scenes/sanding_study.ron's
# session (the warm-up, then the serial and the parallel condition in a counterbalanced order) with
# the simulated operator, then `fleet compare` gives the paired tests (study.md, study.json).
set -e
FLEET=${FLEET:-fleet}
cd "$(dirname "$0")/../.."
for p in 0 1 2 3 4 5 6 7 8 9; do
  $FLEET schedule scenes/sanding_study.ron --participant $p --force --out "results/sanding_study/p$p"
done
$FLEET compare results/sanding_study
