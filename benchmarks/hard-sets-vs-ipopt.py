#!/usr/bin/env python3
"""The hard-set targets of issue 18 against a stronger reference than `best_known`.

IPOPT (benchmarks/results/ipopt-hard) found better plans than the frozen `best_known` on
some hard entries. This script takes, per entry, the larger of `best_known` and the best
IPOPT value, and counts for every solver of benchmarks/results/hard-sets how many entries
its median value reaches at 99.9 % and 99.5 % of that reference (and of `best_known`
alone, which is what the hard-sets report counts).

    python3 benchmarks/hard-sets-vs-ipopt.py [HARD_SETS_CSV IPOPT_HARD_CSV]

Standard library only.
"""

import csv
import statistics
import sys
from collections import defaultdict


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def main():
    hard = sys.argv[1] if len(sys.argv) > 1 else "benchmarks/results/hard-sets/results.csv"
    ipopt = sys.argv[2] if len(sys.argv) > 2 else "benchmarks/results/ipopt-hard/results.csv"
    hs, ip = rows(hard), rows(ipopt)
    known = {r["instance"]: float(r["best_known"]) for r in hs}
    peer = defaultdict(lambda: float("-inf"))
    for r in ip:
        if r["solver"].startswith("ipopt") and r["value"]:
            peer[r["instance"]] = max(peer[r["instance"]], float(r["value"]))
    ref = {i: max(k, peer[i]) for i, k in known.items()}
    better = [i for i in known if peer[i] > known[i]]
    gain = max(((peer[i] - known[i]) / abs(known[i]) for i in better), default=0.0)
    print(f"IPOPT beats best_known on {len(better)} of {len(known)} entries, by up to {100 * gain:.3f} %")
    print()
    print("| solver | entries | >= 99.9 % of max(best_known, IPOPT) | >= 99.5 % | >= 99.9 % of best_known | >= 99.5 % |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for solver in sorted({r["solver"] for r in hs}):
        vals = defaultdict(list)
        for r in hs:
            if r["solver"] == solver and r["value"]:
                vals[r["instance"]].append(float(r["value"]))
        med = {i: statistics.median(v) for i, v in vals.items()}

        def count(reference, gap):
            # The harness's relative gap: (reference - value) / |reference|.
            return sum(1 for i, v in med.items() if reference[i] - v <= gap * abs(reference[i]))

        print(
            f"| {solver} | {len(med)} | {count(ref, 1e-3)} | {count(ref, 5e-3)} "
            f"| {count(known, 1e-3)} | {count(known, 5e-3)} |"
        )


if __name__ == "__main__":
    main()
