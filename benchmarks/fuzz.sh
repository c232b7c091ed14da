#!/usr/bin/env bash
# The parsers' fuzz run: 100 000 mutants of valid documents per parser (CI runs 2000 of
# each through the same test, `tests/fuzz_parsers.rs`). Writes the counts of accepted and
# rejected mutants and the peak resident memory to benchmarks/results/fuzz/counts.json.
# A wrong outcome (a panic, an accepted nonsense value, a rejection that does not exit 2)
# fails the run and prints the offending input. Extra arguments go to the test binary
# (`benchmarks/fuzz.sh serve_messages` runs one parser; the others' counts are kept).
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p benchmarks/results/fuzz
LCV_FUZZ_CASES="${LCV_FUZZ_CASES:-100000}" LCV_FUZZ_OUT="$PWD/benchmarks/results/fuzz/counts.json" \
    cargo test --release --test fuzz_parsers -- "$@"
