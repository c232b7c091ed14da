"""HiGHS's HiPO interior-point method (and IPX, PDLP) on an LP file: the relaxation's root
LP written by `examples/highs_nodes.rs` (its fifth argument), to compare with Clarabel's
solve of the same LP (benchmarks/results/certify-speed/README.md, fourth round).

HiPO ships in the PyPI packages highspy and highspy-extras (the Rust crate `highs-sys`
would build it only with an OpenBLAS fetched from GitHub). Set-up and run, from the
repository root:

    python3 -m venv .venv-highs && .venv-highs/bin/pip install highspy==1.16.0 highspy-extras==1.16.0
    cargo run --release --features highs --example highs_nodes -- I.json 0 simplex 0.001 root.mps
    .venv-highs/bin/python benchmarks/peers/hipo_root.py root.mps hipo 1

Arguments: the LP file, the method (`hipo`, `ipx`, `pdlp`; default `hipo`), the threads
(default 1) and the time limit in seconds (default 600). Prints HiGHS's log (HiPO's
analysis and factorisation sizes among it), then one line: method, threads, wall time of
the solve, model status, objective, iterations. The objective is HiGHS's own, not a safe
bound: this script measures speed; `highs_nodes` computes the safe bound for IPX and
PDLP from their dual points.
"""

import sys
import time

import highspy


def main() -> None:
    path = sys.argv[1]
    method = sys.argv[2] if len(sys.argv) > 2 else "hipo"
    threads = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    limit = float(sys.argv[4]) if len(sys.argv) > 4 else 600.0
    h = highspy.Highs()
    h.setOptionValue("output_flag", True)
    if h.readModel(path) != highspy.HighsStatus.kOk:
        sys.exit(f"{path}: HiGHS could not read the model")
    h.setOptionValue("presolve", "off")
    h.setOptionValue("solver", method)
    h.setOptionValue("run_crossover", "off")
    h.setOptionValue("threads", threads)
    h.setOptionValue("time_limit", limit)
    t0 = time.time()
    h.run()
    info = h.getInfo()
    iterations = info.pdlp_iteration_count if method == "pdlp" else info.ipm_iteration_count
    print(
        f"method {method} threads {threads} time {time.time() - t0:.3f} s status {h.getModelStatus()} "
        f"objective {info.objective_function_value:.9g} iterations {iterations}"
    )


if __name__ == "__main__":
    main()
