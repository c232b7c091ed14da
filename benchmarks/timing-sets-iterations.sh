#!/bin/sh
# How many iterations pqn-speed needs on the frozen timing sets (issue 18): pqn-speed with
# its stall test off, stopped after K iterations (K = 10 ... 1000; each solve is a prefix
# of the longest one, the method being deterministic), every solve from the set's start
# plan, one repetition, and the share within 0.1 % of each entry's best_known plan.
# Writes OUT/itK/ (one results directory per K) and prints the table.
#   sh benchmarks/timing-sets-iterations.sh [OUT]
set -e
OUT=${1:-/tmp/lcv-timing-sets-iterations}
LCV=${LCV:-target/release/lcv}
mkdir -p "$OUT"
for k in 10 20 40 80 160 320 1000; do
  cat > "$OUT/it$k.toml" <<TOML
name = "timing-sets-iterations-$k"
kind = "open-loop"
seed = 1
repetitions = 1
time_limit_s = 30.0
max_iterations = $k
[[instances]]
name = "cold"
timing_set = "paper-3mat-cold"
[[instances]]
name = "warm"
timing_set = "paper-3mat-warm"
[[solvers]]
name = "pqn-speed"
label = "pqn-speed-no-stall"
settings = { stall_window = 0 }
TOML
  rm -rf "$OUT/it$k"
  "$LCV" bench --suite "$OUT/it$k.toml" --out "$OUT/it$k" --no-report
done
python3 - "$OUT" <<'PY'
import csv, sys
out = sys.argv[1]
print("| iterations (at most) | cold within 0.1 % of best_known | warm | all |")
print("| ---: | ---: | ---: | ---: |")
for k in [10, 20, 40, 80, 160, 320, 1000]:
    rows = list(csv.DictReader(open(f"{out}/it{k}/results.csv")))
    ok = {s: sum((float(r["best_known"]) - float(r["value"])) / abs(float(r["best_known"])) <= 1e-3 for r in rows if r["set"] == s) for s in ("cold", "warm")}
    print(f"| {k} | {ok['cold']} of 20 | {ok['warm']} of 60 | {ok['cold'] + ok['warm']} of 80 |")
PY
