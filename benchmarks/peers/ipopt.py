#!/usr/bin/env python3
"""The IPOPT peer: CasADi + IPOPT on the MPC problem of one lcv instance, as a solver of
the `external` protocol (lcv-external/1; benchmarks/README.md, "External solvers").

This is what a do-mpc or CasADi user would write for the same problem. It reads the
request on stdin, builds the horizon's dynamics from the instance document (DESIGN.md
sections 2 and 3), solves with IPOPT from the start plan and writes the plan on stdout.

The decision variables are the speeds r_1..r_{T-1} (r_0 is the instance's), boxed by
[r_min, r_max], with the rate limits u_min <= r_{k+1} - r_k <= u_max as linear
constraints: the clamp of the model is then never active. IPOPT needs a twice
differentiable problem, and the model has kinks; the smooth reading, with widths
EPS_SPEED (volumes per step) and EPS_LOAD (a fraction of each station's capacity):

- transport: the interpolation weight of shift s is the tent max(0, 1 - |r - s|); here
  |a| is sqrt(a^2 + EPS_SPEED^2) and max(0, a) is (a + sqrt(a^2 + EPS_SPEED^2)) / 2;
- picking: the station picks min(load, capacity), here
  (load + c - sqrt((load - c)^2 + (EPS_LOAD c)^2)) / 2, taken from its volumes in
  proportion to their content (divided by load + a tiny constant);
- metered infeed: q per step spread at density q / max(r, 1) over the first volumes and
  the rest in volume 0, with the same smooth max.

The plan is scored again on the true model by lcv, so the smoothing only steers the
search. Requires `pip install casadi` (IPOPT ships with it). Reports IPOPT's own solve
time (`solve_time_s`, without building the expression graph) besides the process time
lcv measures.
"""
import json
import sys
import time

import casadi as ca

EPS_SPEED = 1e-2
EPS_LOAD = 1e-2
TINY = 1e-9


def smax0(a, eps):
    return 0.5 * (a + ca.sqrt(a * a + eps * eps))


def sabs(a, eps):
    return ca.sqrt(a * a + eps * eps)


def smin(a, b, eps):
    return 0.5 * (a + b - ca.sqrt((a - b) ** 2 + eps * eps))


def step_function(inst):
    """One step of the model (DESIGN.md section 2) as a CasADi function
    (x, r, phi) -> (x_next, step value), built once and rolled over the horizon."""
    model = inst["model"]
    belt = model["belt"]
    econ = model["economics"]
    n = len(model["materials"])
    m = belt["volumes"]
    metered = belt["infeed_mode"] == "metered"
    targeted = [any(st["material"] == i for st in belt["stations"]) for i in range(n)]
    shifts = range(0, int(belt["r_max"]) + 2)
    xs = ca.SX.sym("x", n * m)
    r = ca.SX.sym("r")
    phi = ca.SX.sym("phi", n)
    w = {s: smax0(1 - sabs(r - s, EPS_SPEED), EPS_SPEED) for s in shifts}
    value = 0
    y = []
    for i in range(n):
        x = [xs[i * m + j] for j in range(m)]
        dens = phi[i] / (1 + smax0(r - 1, EPS_SPEED)) if metered else phi[i]
        yi = [sum(w[s] * (x[j - s] if j - s >= 0 else dens) for s in shifts) for j in range(m)]
        entered = sum(w[s] * s for s in shifts) * dens
        if metered:
            yi[0] = yi[0] + (phi[i] - entered)
            entered = phi[i]
        out = sum(w[s] * sum(x[l] for l in range(max(0, m - s), m)) for s in shifts)
        value += econ["tipping_fee"] * entered
        if targeted[i]:
            value -= econ["opportunity_cost"][i] * out
        y.append(yi)
    for st in belt["stations"]:
        i, a, b, c = st["material"], st["first"], st["end"], st["capacity"]
        load = sum(y[i][a:b])
        picked = smin(load, c, EPS_LOAD * c)
        keep = 1 - picked / (load + TINY)
        for j in range(a, b):
            y[i][j] = y[i][j] * keep
        value += econ["price"][i] * picked
    x_next = ca.vertcat(*[y[i][j] for i in range(n) for j in range(m)])
    return ca.Function("step", [xs, r, phi], [x_next, value])


def objective(inst, speeds):
    """J of the speeds (a 1 x T row) on the smooth model: the step rolled over the horizon."""
    T = inst["horizon"]
    roll = step_function(inst).mapaccum("roll", T)
    x0 = ca.DM(inst["start"]["x"])
    phi = ca.DM(inst["forecast"]).T
    X, R = roll(x0, speeds, phi)
    J = ca.sum2(R)
    if inst.get("terminal") is not None:
        J += ca.dot(ca.DM(inst["terminal"]), X[:, T - 1])
    return J


def main():
    req = json.load(sys.stdin)
    if req.get("protocol") != "lcv-external/1":
        print(f"ipopt peer: protocol {req.get('protocol')!r}, expected lcv-external/1", file=sys.stderr)
        sys.exit(2)
    inst = req["instance"]
    belt = inst["model"]["belt"]
    T = inst["horizon"]
    r0 = inst["start"]["r"]
    start = req["start"]
    # The start plan's speeds (clamped, as the model does) are the first guess.
    guess, r = [], r0
    for k in range(T - 1):
        r = min(max(r + start[k], belt["r_min"]), belt["r_max"])
        guess.append(r)
    z = ca.MX.sym("r", T - 1)
    speeds = ca.horzcat(ca.MX(r0), z.T)
    J = objective(inst, speeds)
    g = speeds[0, 1:].T - speeds[0, : T - 1].T
    budget = req.get("budget", {})
    opts = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.tol": 1e-8,
        "ipopt.max_iter": int(budget.get("max_iterations", 3000)),
        "ipopt.max_wall_time": float(budget.get("time_limit_s", 1e6)),
        "ipopt.sb": "yes",
    }
    solver = ca.nlpsol("peer", "ipopt", {"x": z, "f": -J, "g": g}, opts)
    t0 = time.perf_counter()
    sol = solver(
        x0=guess, lbx=belt["r_min"], ubx=belt["r_max"], lbg=belt["u_min"], ubg=belt["u_max"]
    )
    solve_s = time.perf_counter() - t0
    stats = solver.stats()
    rs = [r0] + [float(v) for v in sol["x"].full().ravel()]
    lo, hi = belt["u_min"], belt["u_max"]
    plan = [min(max(rs[k + 1] - rs[k], lo), hi) for k in range(T - 1)] + [0.0]
    status = {
        "Solve_Succeeded": "converged",
        "Solved_To_Acceptable_Level": "converged",
        "Maximum_Iterations_Exceeded": "iteration-limit",
        "Maximum_WallTime_Exceeded": "time-limit",
        "Maximum_CpuTime_Exceeded": "time-limit",
    }.get(stats.get("return_status"), "numerical-failure")
    print(f"ipopt peer: {stats.get('return_status')}, {stats.get('iter_count')} iterations", file=sys.stderr)
    print(json.dumps({"plan": plan, "iterations": int(stats.get("iter_count", 0)), "status": status, "solve_time_s": solve_s}))


if __name__ == "__main__":
    main()
