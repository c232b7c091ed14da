#!/bin/sh
# Certified gap of `best_known` on the hard sets (issue 20): `lcv certify` on each of the
# 24 entries of benchmarks/instances/hard-{hopper,metered}.json from its best_known plan
# (the first incumbent), no local solvers (the whole budget to the relaxation), TIME_S
# seconds each (default 60), one at a time. Writes OUT/{set}-{k}.json (default
# benchmarks/results/certify-hard) and OUT/load.txt (uptime before each entry); the table
# in OUT/README.md is made from them by hand-run python (see that file). ENTRIES (default
# all 24) picks entries as SET-K words, e.g. ENTRIES="hopper-4 metered-2".
#   sh benchmarks/certify-hard.sh [OUT] [TIME_S]
set -e
OUT=${1:-benchmarks/results/certify-hard}
TIME_S=${2:-60}
LCV=${LCV:-target/release/lcv}
if [ -z "$ENTRIES" ]; then
  for set in hopper metered; do
    for k in 0 1 2 3 4 5 6 7 8 9 10 11; do
      ENTRIES="$ENTRIES $set-$k"
    done
  done
fi
mkdir -p "$OUT"
for e in $ENTRIES; do
  set=${e%-*}
  k=${e##*-}
  echo "$set $k $(uptime)" >> "$OUT/load.txt"
  nice -n 10 "$LCV" certify --instance "benchmarks/instances/hard-$set.json" --entry "$k" \
    --time-s "$TIME_S" --local none --json --quiet > "$OUT/$set-$k.json"
done
echo "done $(uptime)" >> "$OUT/load.txt"
