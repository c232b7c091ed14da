#!/usr/bin/env python3
"""The certified gaps of this run against the timing set's best_known plans of today.

The run (`lcv bench --suite benchmarks/certify.toml`) measured each instance's certified
gap against the best plan any of its solvers found. The cold timing set has since carried
best_known plans (the IPOPT peer's, polished; benchmarks/README.md, "What the timing sets
show"). This script takes per instance the tightest bound of the run and, as the
reference, the larger of the run's best value and best_known, checks that no bound lies
below a best-known value (that would be a wrong bound), and prints the gap figures both
ways: `(bound - reference) / |bound|`.

    python3 benchmarks/results/certify/against-best-known.py

Standard library only.
"""

import csv
import json
import os
import statistics

HERE = os.path.dirname(os.path.abspath(__file__))
rows = list(csv.DictReader(open(os.path.join(HERE, "results.csv"))))
cold = json.load(open(os.path.join(HERE, "../../instances/paper-3mat-cold.json")))
known = {e["instance"]["name"]: e["best_known"]["value"] for e in cold["entries"]}
gaps = {"run's best plan": [], "best_known": []}
for name in sorted({r["formulation"] for r in rows}):
    mine = [r for r in rows if r["formulation"] == name]
    bound = min(float(r["bound"]) for r in mine if r["bound"])
    best = max(float(r["value"]) for r in mine)
    assert bound >= known[name] - 1e-9 * max(1.0, abs(known[name])), (name, bound, known[name])
    gaps["run's best plan"].append((bound - best) / abs(bound))
    gaps["best_known"].append((bound - max(best, known[name])) / abs(bound))
for what, g in gaps.items():
    print(
        f"against the {what}: median certified gap {100 * statistics.median(g):.3f} %, "
        f"within 1 % on {sum(x <= 0.01 for x in g)} of {len(g)}, within 0.5 % on {sum(x <= 0.005 for x in g)}"
    )
