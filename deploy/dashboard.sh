#!/usr/bin/env bash
# A live page of one or more runs on 127.0.0.1: learning curves per target, the L-SA
# diagnostics, the learner's speed and losses, the latest evaluation, updated from the runs'
# CSV files as they grow. `deploy/dashboard.sh --help` lists the options.
#
#   deploy/dashboard.sh RUN_DIR... [--port P]
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
"$ROOT/deploy/build.sh" dashboard
exec "$ROOT/target/release/dashboard" "$@"
