#!/usr/bin/env bash
# One L-SA training run: the storage daemon, the learner and N actors on a fresh iceoryx2
# prefix, every line of their logs on stdout with the process named. A dead actor or daemon is
# restarted (the daemon from its snapshot), a dead learner resumed from its last checkpoint.
# At the update budget, the wall-clock budget or Ctrl-C everything stops cleanly: the learner
# writes a checkpoint, the daemon a snapshot; then the figures are drawn and the checkpoints
# not yet evaluated (the last one included) are scored into eval.csv. An evaluator scores each
# checkpoint as it appears meanwhile. `deploy/run.sh --help` lists the options.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"

usage() {
    cat <<'USAGE'
usage: deploy/run.sh [options]

  --map NAME              studio, studio-2n2h (default), maze-2n2h, studio-6n, studio-3n3h,
                          studio-8n; tiny-2n (2 targets, 256x256: a quick check)
  --method NAME           lsa (default), gdan, a5c, a3c, or an ablation row: uniform-sampling,
                          a5c-sampling, adaptive-sampling, a5c-querying, active-querying
  --updates N             stop after N learner updates (default 400000, the paper's L-SA
                          budget; 0: until stopped)
  --wall-clock T          also stop after T of training: 45s, 30m, 2h
  --actors N              actor processes (default: 1 per core)
  --actors-per-core K     actor processes per core
  --envs K                episodes each actor plays side by side (default 1)
  --learner-threads N     threads of the learner's matrix products (default 1)
  --device cpu|cuda       where the learner trains (default cpu; cuda takes the learner that
                          `deploy/cuda.sh build` makes, target/cuda/release/learner)
  --max-grad-norm N|off   clip each update's gradient to global norm N (default off; the
                          paper's 10 makes the agent avoid targets, see docs/learning-check)
  --checkpoint-every N    learner updates between checkpoints (default 5000)
  --capacity N            goal storage capacity (default 100000)
  --warmup N              goal states before learning starts (default 1000)
  --snapshot-secs N       seconds between goal-storage snapshots (default 60)
  --seed S                seed of the network and the actors (default 1)
  --run-dir DIR           where the run's files go (default runs/<map>-<method>-<time>)
  --resume                continue the run in --run-dir from its checkpoint and snapshot
  --prefix P              iceoryx2 prefix (default: derived from this shell's pid)
  --eval-episodes N       greedy episodes per checkpoint evaluation (default 500)
  --bin-dir DIR           take the binaries from DIR instead of building them
  -h, --help              this text
USAGE
}

die() {
    echo "run.sh: $*" >&2
    exit 2
}

MAP=studio-2n2h
METHOD=lsa
UPDATES=400000
WALL=""
ACTORS=""
PER_CORE=1
ENVS=1
LEARNER_THREADS=1
DEVICE=cpu
MAX_GRAD_NORM=off
CHECKPOINT_EVERY=5000
CAPACITY=100000
WARMUP=1000
SNAPSHOT_SECS=60
SEED=1
RUN_DIR=""
RESUME=0
PREFIX=""
EVAL_EPISODES=500
BIN=""

need() { [[ $# -ge 2 && -n "$2" ]] || die "$1 needs a value (see --help)"; }
count() {
    [[ "$2" =~ ^[0-9]{1,9}$ ]] || die "$1 takes a whole number, not \`$2\`"
}

while [[ $# -gt 0 ]]; do
    case "$1" in
    --map) need "$@"; MAP="$2"; shift 2 ;;
    --method) need "$@"; METHOD="$2"; shift 2 ;;
    --updates) need "$@"; count "$1" "$2"; UPDATES="$2"; shift 2 ;;
    --wall-clock) need "$@"; WALL="$2"; shift 2 ;;
    --actors) need "$@"; count "$1" "$2"; ACTORS="$2"; shift 2 ;;
    --actors-per-core) need "$@"; count "$1" "$2"; PER_CORE="$2"; shift 2 ;;
    --envs) need "$@"; count "$1" "$2"; ENVS="$2"; shift 2 ;;
    --learner-threads) need "$@"; count "$1" "$2"; LEARNER_THREADS="$2"; shift 2 ;;
    --max-grad-norm) need "$@"; MAX_GRAD_NORM="$2"; shift 2 ;;
    --device) need "$@"; DEVICE="$2"; shift 2 ;;
    --checkpoint-every) need "$@"; count "$1" "$2"; CHECKPOINT_EVERY="$2"; shift 2 ;;
    --capacity) need "$@"; count "$1" "$2"; CAPACITY="$2"; shift 2 ;;
    --warmup) need "$@"; count "$1" "$2"; WARMUP="$2"; shift 2 ;;
    --snapshot-secs) need "$@"; count "$1" "$2"; SNAPSHOT_SECS="$2"; shift 2 ;;
    --seed) need "$@"; count "$1" "$2"; SEED="$2"; shift 2 ;;
    --run-dir) need "$@"; RUN_DIR="$2"; shift 2 ;;
    --resume) RESUME=1; shift ;;
    --prefix) need "$@"; PREFIX="$2"; shift 2 ;;
    --eval-episodes) need "$@"; count "$1" "$2"; EVAL_EPISODES="$2"; shift 2 ;;
    --bin-dir) need "$@"; BIN="$2"; shift 2 ;;
    -h | --help) usage; exit 0 ;;
    *) die "unknown option \`$1\` (see --help)" ;;
    esac
done

WALL_SECS=0
if [[ -n "$WALL" ]]; then
    [[ "$WALL" =~ ^([1-9][0-9]{0,6})([smh])$ ]] ||
        die "--wall-clock takes a time such as 45s, 30m or 2h, not \`$WALL\`"
    n=$((10#${BASH_REMATCH[1]}))
    case "${BASH_REMATCH[2]}" in
    s) WALL_SECS=$n ;;
    m) WALL_SECS=$((n * 60)) ;;
    h) WALL_SECS=$((n * 3600)) ;;
    esac
fi
CORES=$(nproc)
if [[ -z "$ACTORS" ]]; then
    [[ "$PER_CORE" -ge 1 ]] || die "--actors-per-core must be at least 1"
    ACTORS=$((PER_CORE * CORES))
fi
[[ "$ACTORS" -ge 1 && "$ACTORS" -le 64 ]] || die "--actors must be between 1 and 64 (got $ACTORS)"
[[ "$ENVS" -ge 1 && "$ENVS" -le 64 ]] || die "--envs must be between 1 and 64 (got $ENVS)"
[[ "$CHECKPOINT_EVERY" -ge 1 ]] || die "--checkpoint-every must be at least 1"
[[ "$EVAL_EPISODES" -ge 1 ]] || die "--eval-episodes must be at least 1"

if [[ -z "$RUN_DIR" ]]; then
    [[ "$RESUME" -eq 0 ]] || die "--resume needs --run-dir"
    RUN_DIR="$ROOT/runs/$MAP-$METHOD-$(date +%Y%m%d-%H%M%S)"
fi
if [[ "$RESUME" -eq 1 && ! -d "$RUN_DIR" ]]; then
    die "cannot resume $RUN_DIR: no such directory"
fi
PREFIX="${PREFIX:-r$$}"
[[ "$PREFIX" =~ ^[A-Za-z0-9_-]{1,40}$ ]] ||
    die "--prefix takes 1 to 40 characters from A-Z, a-z, 0-9, '-' and '_'"

if [[ -z "$BIN" ]]; then
    echo "[run] building the binaries (release)"
    (cd "$ROOT" && cargo build --release --quiet -p actor -p storage-daemon -p learner) ||
        die "the build failed"
    BIN="$ROOT/target/release"
fi
for b in actor storage-daemon learner; do
    [[ -x "$BIN/$b" ]] || die "no $b binary in $BIN"
done
# The GPU learner is its own build (deploy/cuda.sh build); with --bin-dir, DIR/learner is it.
LEARNER_BIN="$BIN/learner"
if [[ "$DEVICE" == cuda && "$BIN" == "$ROOT/target/release" ]]; then
    LEARNER_BIN="$ROOT/target/cuda/release/learner"
    [[ -x "$LEARNER_BIN" ]] || die "--device cuda needs the GPU learner: run deploy/cuda.sh build"
fi

DAEMON_ARGS=(run --run-dir "$RUN_DIR" --prefix "$PREFIX" --map "$MAP" --method "$METHOD"
    --capacity "$CAPACITY" --warmup "$WARMUP" --seed "$SEED" --snapshot-secs "$SNAPSHOT_SECS")
LEARNER_ARGS=(run --run-dir "$RUN_DIR" --prefix "$PREFIX" --map "$MAP" --method "$METHOD"
    --updates "$UPDATES" --checkpoint-every "$CHECKPOINT_EVERY" --seed "$SEED"
    --max-grad-norm "$MAX_GRAD_NORM" --device "$DEVICE")
[[ "$RESUME" -eq 1 ]] && LEARNER_ARGS+=(--resume)

# Every value is checked before anything starts: a bad map, method or number, or a run
# directory that already holds a run (without --resume), is one line and no run.
"$BIN/storage-daemon" "${DAEMON_ARGS[@]}" --check >/dev/null || exit 2
"$LEARNER_BIN" "${LEARNER_ARGS[@]}" --check >/dev/null || exit 2
mkdir -p "$RUN_DIR"
rm -f "$RUN_DIR/finished" # written again when this run reaches its budget

# The machine in words, for the results: CPU model, cores, memory.
MACHINE="$(sed -n 's/^model name[[:space:]]*: //p' /proc/cpuinfo 2>/dev/null | head -n 1 | tr -d '"\\')"
MACHINE="${MACHINE:-an unknown CPU}, $CORES cores$(awk '/^MemTotal:/ { printf ", %.0f GiB", $2 / 1048576 }' /proc/meminfo 2>/dev/null)"
write_run_json() {
    local tmp="$RUN_DIR/run.json.tmp.$$"
    cat >"$tmp" <<JSON
{
  "map": "$MAP",
  "method": "$METHOD",
  "actors": $ACTORS,
  "envs_per_actor": $ENVS,
  "updates": $UPDATES,
  "wall_clock": "${WALL:-none}",
  "learner_threads": $LEARNER_THREADS,
  "max_grad_norm": "$MAX_GRAD_NORM",
  "device": "$DEVICE",
  "seed": $SEED,
  "prefix": "$PREFIX",
  "resumed": $([[ "$RESUME" -eq 1 ]] && echo true || echo false),
  "started": "$(date -u +%Y-%m-%dT%H:%M:%SZ)",
  "cores": $CORES,
  "machine": "$MACHINE"
}
JSON
    mv "$tmp" "$RUN_DIR/run.json"
}
write_run_json

tag() { sed -u "s/^/[$1] /"; }

DAEMON=0
LEARNER=0
declare -a ACTOR_PIDS
start_daemon() {
    "$BIN/storage-daemon" "${DAEMON_ARGS[@]}" > >(tag daemon) 2>&1 &
    DAEMON=$!
}
start_learner() {
    local args=("${LEARNER_ARGS[@]}")
    if [[ "$1" == resume && ! " ${args[*]} " =~ " --resume " ]]; then
        args+=(--resume)
    fi
    RAYON_NUM_THREADS="$LEARNER_THREADS" "$LEARNER_BIN" "${args[@]}" > >(tag learner) 2>&1 &
    LEARNER=$!
}
EVALUATOR=0
start_evaluator() {
    # Scores each new checkpoint as it appears (eval.csv, the learning curve); one thread.
    RAYON_NUM_THREADS=1 "$BIN/actor" eval --run-dir "$RUN_DIR" --all --watch \
        --episodes "$EVAL_EPISODES" > >(tag eval) 2>&1 &
    EVALUATOR=$!
}
start_actor() {
    local i=$1
    RAYON_NUM_THREADS=1 "$BIN/actor" run --prefix "$PREFIX" --map "$MAP" --actor-id "$i" \
        --envs "$ENVS" --seed "$SEED" > >(tag "actor $i") 2>&1 &
    ACTOR_PIDS[i]=$!
}

alive() { [[ "$1" -gt 0 ]] && kill -0 "$1" 2>/dev/null; }
status_of() {
    local s=0
    wait "$1" 2>/dev/null || s=$?
    echo "$s"
}

FINISHED=0
finish() {
    local why="$1"
    [[ "$FINISHED" -eq 1 ]] && return
    FINISHED=1
    trap - INT TERM
    echo "[run] stopping: $why"
    case "$why" in
    *budget*) echo "$why" >"$RUN_DIR/finished" ;;
    esac
    for pid in "${ACTOR_PIDS[@]}"; do alive "$pid" && kill -TERM "$pid" 2>/dev/null || true; done
    for pid in "${ACTOR_PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
    if alive "$LEARNER"; then
        kill -TERM "$LEARNER" 2>/dev/null || true
        wait "$LEARNER" 2>/dev/null || true
    fi
    if alive "$DAEMON"; then
        kill -TERM "$DAEMON" 2>/dev/null || true
        wait "$DAEMON" 2>/dev/null || true
    fi
    if alive "$EVALUATOR"; then
        kill -TERM "$EVALUATOR" 2>/dev/null || true
        wait "$EVALUATOR" 2>/dev/null || true
    fi
    if ls "$RUN_DIR"/checkpoints/checkpoint-*.safetensors >/dev/null 2>&1; then
        echo "[run] evaluating the checkpoints not yet in eval.csv, the last one included"
        "$BIN/actor" eval --run-dir "$RUN_DIR" --all --episodes "$EVAL_EPISODES" |
            tag eval || echo "[run] the evaluation failed"
    fi
    "$BIN/storage-daemon" plot "$RUN_DIR" >/dev/null || echo "[run] drawing the figures failed"
    "$BIN/storage-daemon" cleanup --prefix "$PREFIX" >/dev/null || true
    echo "[run] done: $RUN_DIR (figures in $RUN_DIR/plots)"
}
trap 'finish "interrupted"; exit 130' INT TERM

echo "[run] $METHOD on $MAP: $ACTORS actor(s) × $ENVS env(s) on $CORES cores, budget" \
    "$UPDATES updates${WALL:+, wall clock $WALL}; prefix $PREFIX; $RUN_DIR"
start_daemon
start_learner fresh
for ((i = 0; i < ACTORS; i++)); do start_actor "$i"; done
start_evaluator
STARTED=$(date +%s)

LEARNER_RESTARTS=0
DAEMON_RESTARTS=0
while true; do
    sleep 0.5
    if [[ "$WALL_SECS" -gt 0 && $(($(date +%s) - STARTED)) -ge "$WALL_SECS" ]]; then
        finish "wall-clock budget of $WALL reached"
        break
    fi
    if ! alive "$LEARNER"; then
        s=$(status_of "$LEARNER")
        if [[ "$s" -eq 0 ]]; then
            finish "update budget reached"
            break
        fi
        LEARNER_RESTARTS=$((LEARNER_RESTARTS + 1))
        if [[ "$LEARNER_RESTARTS" -gt 5 ]]; then
            finish "the learner died $LEARNER_RESTARTS times (last exit status $s)"
            exit 1
        fi
        if ls "$RUN_DIR"/checkpoints/checkpoint-*.safetensors >/dev/null 2>&1; then
            echo "[run] the learner exited with status $s; resuming it from its last checkpoint"
            start_learner resume
        else
            echo "[run] the learner exited with status $s before its first checkpoint; restarting it"
            start_learner fresh
        fi
    fi
    if ! alive "$DAEMON"; then
        s=$(status_of "$DAEMON")
        DAEMON_RESTARTS=$((DAEMON_RESTARTS + 1))
        if [[ "$DAEMON_RESTARTS" -gt 5 ]]; then
            finish "the storage daemon died $DAEMON_RESTARTS times (last exit status $s)"
            exit 1
        fi
        echo "[run] the storage daemon exited with status $s; restarting it from its snapshot"
        start_daemon
    fi
    if ! alive "$EVALUATOR"; then
        s=$(status_of "$EVALUATOR")
        echo "[run] the evaluator exited with status $s; restarting it"
        start_evaluator
    fi
    for ((i = 0; i < ACTORS; i++)); do
        if ! alive "${ACTOR_PIDS[i]}"; then
            s=$(status_of "${ACTOR_PIDS[i]}")
            echo "[run] actor $i exited with status $s; restarting it"
            start_actor "$i"
        fi
    done
done
