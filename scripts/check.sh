#!/usr/bin/env bash
# The local check that equals CI, cheapest step first: formatting, lints, the README's
# test command, the Python package's tests, then 90 s of the fuzzer (opde-fuzz). Run it before every commit.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo fmt --check"
cargo fmt --all -- --check
cargo fmt --manifest-path crates/python/Cargo.toml -- --check

echo "== cargo clippy -D warnings"
cargo clippy --release --workspace --all-targets --locked -- -D warnings

echo "== tests (the README's test command)"
cargo test --release --workspace

echo "== the Python package (README: pip install ./crates/python; python -m pytest crates/python/tests)"
# A fresh virtual environment from PyPI (maturin, numpy, pytest); the wheel's Rust build shares
# the workspace's target folder, so it reuses what the tests above compiled.
python3 -m venv --clear target/py-venv
CARGO_TARGET_DIR="$PWD/target" target/py-venv/bin/pip install --quiet ./crates/python pytest
OPDE_BIN="$PWD/target/release/opde" target/py-venv/bin/python -m pytest -q crates/python/tests

echo "== a short fuzz run (90 s of mutated inputs; any panic, hang or memory blow-up fails)"
cargo run --release --locked -q -p opde-fuzz -- run --seconds 90 --seed "${OPDE_FUZZ_SEED:-14}" \
  --out target/fuzz-ci --fail-on-finding
