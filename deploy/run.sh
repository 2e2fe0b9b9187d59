#!/usr/bin/env bash
# One L-SA training run: the storage daemon, the learner and N actors on a fresh iceoryx2
# prefix, every line of their logs on stdout with the process named. A dead actor or daemon is
# restarted (the daemon from its snapshot), a dead learner resumed from its last checkpoint.
# At the update budget, the wall-clock budget or Ctrl-C everything stops cleanly: the learner
# writes a checkpoint, the daemon a snapshot; then the figures are drawn and the checkpoints
# not yet evaluated (the last one included) are scored into eval.csv. An evaluator scores each
# checkpoint as it appears meanwhile. `deploy/run.sh --help` lists the options.
#
# This script builds the binaries (deploy/build.sh, unless --bin-dir names them) and hands over to the
# supervisor (deploy/src), which checks every flag, holds the run directory's lock, writes
# run.json and owns the processes: they die with it, even on kill -9.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BIN=""
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    case "${args[i]}" in
    --bin-dir) BIN="${args[i + 1]:-}" ;;
    --bin-dir=*) BIN="${args[i]#--bin-dir=}" ;;
    esac
done
extra=(--runs-root "$ROOT/runs" --checkout "$ROOT")
if [[ -z "$BIN" ]]; then
    "$ROOT/deploy/build.sh" run
    BIN="$ROOT/target/release"
    extra+=(--bin-dir "$BIN" --cuda-learner "$ROOT/target/cuda/release/learner")
fi
[[ -x "$BIN/supervisor" ]] || {
    echo "run.sh: no supervisor binary in $BIN (cargo build --release -p deploy)" >&2
    exit 2
}
exec "$BIN/supervisor" "$@" "${extra[@]}"
