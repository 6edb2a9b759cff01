#!/usr/bin/env bash
# The local check that equals CI, cheapest step first: formatting, lints, the README's
# test command, then 90 s of the fuzzer (opde-fuzz). Run it before every commit.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy -D warnings"
cargo clippy --release --workspace --all-targets --locked -- -D warnings

echo "== tests (the README's test command)"
cargo test --release --workspace

echo "== a short fuzz run (90 s of mutated inputs; any panic, hang or memory blow-up fails)"
cargo run --release --locked -q -p opde-fuzz -- run --seconds 90 --seed "${OPDE_FUZZ_SEED:-14}" \
  --out target/fuzz-ci --fail-on-finding
