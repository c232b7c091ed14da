#!/usr/bin/env python3
"""Splits one entry of a timing set into one instance per material, for the decomposition
bound of benchmarks/results/certify-speed/README.md ("Fifth round").

Given the speeds, J is a sum of one term per material (its picks, its discharge, its
tipping fee; DESIGN.md section 3): the materials share nothing but the speed. So the sum of
the optimal values of the one-material problems, each free to choose its own speeds, is an
upper bound on the optimum of the whole, and so is the sum of their certified bounds.

    python3 benchmarks/split-by-material.py SET.json ENTRY OUTDIR

writes OUTDIR/mat<i>.json (a one-entry timing set per material, its start plan the
entry's), then e.g. `lcv certify --instance OUTDIR/mat0.json --entry 0 --max-nodes 0`.
"""
import json
import os
import sys


def main():
    if len(sys.argv) != 4:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    path, entry, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    with open(path) as f:
        ts = json.load(f)
    e = ts["entries"][entry]
    inst = e["instance"]
    model = inst["model"]
    n, m = len(model["materials"]), model["belt"]["volumes"]
    os.makedirs(out, exist_ok=True)
    for k in range(n):
        sub = json.loads(json.dumps(inst))
        mo = sub["model"]
        mo["materials"] = [mo["materials"][k]]
        mo["belt"]["stations"] = [dict(st, material=0) for st in mo["belt"]["stations"] if st["material"] == k]
        ec = mo["economics"]
        ec["price"] = [ec["price"][k]]
        ec["opportunity_cost"] = [ec["opportunity_cost"][k]]
        sub["start"]["x"] = inst["start"]["x"][k * m:(k + 1) * m]
        sub["forecast"] = [[row[k]] for row in inst["forecast"]]
        if inst.get("terminal") is not None:
            sub["terminal"] = inst["terminal"][k * m:(k + 1) * m]
        sub["name"] = f"{inst['name']}-material{k}"
        doc = {"schema": ts["schema"], "name": sub["name"], "description": f"material {k} of {path} entry {entry}",
               "entries": [{"instance": sub, "start": e["start"]}]}
        with open(os.path.join(out, f"mat{k}.json"), "w") as f:
            json.dump(doc, f)


if __name__ == "__main__":
    main()
