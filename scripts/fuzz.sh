#!/usr/bin/env bash
# A long fuzz run of opde's readers and loaders: scripts/fuzz.sh MINUTES [JOBS] [SEED].
# Every input runs in a subprocess under a 4 GiB address-space limit and a 10 s timeout;
# findings (input + what it printed) go to target/fuzz/findings/TARGET/. Keep a finding as a
# regression fixture by copying it to crates/fuzz/regressions/TARGET/ once it is fixed.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes="${1:?usage: scripts/fuzz.sh MINUTES [JOBS] [SEED]}"
jobs="${2:-1}"
seed="${3:-$(date +%s)}"
cargo build --release --locked -p opde-fuzz
exec target/release/opde-fuzz run --seconds "$((minutes * 60))" --jobs "$jobs" --seed "$seed" \
  --out target/fuzz
