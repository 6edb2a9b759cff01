#!/usr/bin/env bash
# The local check that equals CI, cheapest step first: formatting, lints, then the README's
# test command. Run it before every commit.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy -D warnings"
cargo clippy --release --workspace --all-targets --locked -- -D warnings

echo "== tests (the README's test command)"
cargo test --release --workspace
