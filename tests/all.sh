#!/usr/bin/env bash
# Every test of the project, as the README's set-up runs it and CI (.ci/run) runs it:
# the Rust tests, then the suites that need more than the Rust toolchain (each installs
# what it needs from the registries or Debian's packages when it is missing).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --release
tests/python.sh
# The real Slurm test of `velmap survey` (installs slurm-wlm and munge when missing; needs root,
# as CI has; about 1-2 minutes; stops the daemons it starts).
tests/slurm/run.sh target/release/velmap
