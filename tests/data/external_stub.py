#!/usr/bin/env python3
"""A stub external solver for tests/external_solver.rs (protocol lcv-external/1).

The mode (first argument) says what it does with the request on stdin:
  hold      the plan of zeros, with iterations, a status and its own solve time;
  start     the start plan unchanged, with a bound of 1e9;
  echo-bad  a plan one entry short;
  outside   a plan with u_0 = 10 * u_max;
  nan       a plan with a NaN (written as the JSON token NaN);
  garbage   text that is not JSON;
  crash     a message on stderr, exit status 3;
  hang      sleeps for 60 s;
  status    the plan of zeros with status "numerical-failure".
"""
import json
import sys
import time

mode = sys.argv[1] if len(sys.argv) > 1 else "hold"
req = json.load(sys.stdin)
assert req["protocol"] == "lcv-external/1"
T = req["instance"]["horizon"]
u_max = req["instance"]["model"]["belt"]["u_max"] if "model" in req["instance"] else 0.02
start = req["start"]
if mode == "hold":
    print(json.dumps({"plan": [0.0] * T, "iterations": 7, "status": "converged", "solve_time_s": 0.25}))
elif mode == "start":
    print(json.dumps({"plan": start, "bound": 1e9}))
elif mode == "echo-bad":
    print(json.dumps({"plan": [0.0] * (T - 1)}))
elif mode == "outside":
    print(json.dumps({"plan": [10 * u_max] + [0.0] * (T - 1)}))
elif mode == "nan":
    print('{"plan": [NaN' + ", 0.0" * (T - 1) + "]}")
elif mode == "garbage":
    print("this is not json")
elif mode == "crash":
    print("stub: deliberate failure", file=sys.stderr)
    sys.exit(3)
elif mode == "hang":
    time.sleep(60)
elif mode == "status":
    print(json.dumps({"plan": [0.0] * T, "status": "numerical-failure"}))
