#!/usr/bin/env bash
# The system benchmark: the whole run (daemon, learner, actors) for a fixed time at several actor
# counts, next to the learner-alone bound measured on the same machine just before; the same
# with --hosts N actors all on this host against all on an "actor host" (a second run.sh joined
# over zenoh on loopback); then the process boundary measured on its own (rollouts over shared
# memory against a Unix socket with bincode, the weights broadcast to 20 processes) and the
# bridge's (rollouts and the weights through two bridges against iceoryx2 alone).
#
#   deploy/bench.sh [--seconds 60] [--actors "2 4 8 20"] [--hosts 2] [--learner-threads 1]
#                   [--bin-dir DIR]
#
# Each row is a fresh run.sh run of --seconds (warm-up included); rates are the means of
# learner.csv's rows after the first 10 s of training. "learner busy" is the share of wall time
# the learner spent in optimizer steps, "lag" the mean policy lag in weight versions.
# --hosts 0 leaves the comparison of hosts out.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
SECS=60
COUNTS="2 4 8 20"
HOSTS=2
THREADS=1
BIN=""
die() {
    echo "bench.sh: $*" >&2
    exit 2
}
while [[ $# -gt 0 ]]; do
    case "$1" in
    --seconds) [[ "${2:-}" =~ ^[1-9][0-9]*$ ]] || die "--seconds takes a whole number"; SECS="$2"; shift 2 ;;
    --actors) [[ "${2:-}" =~ ^[0-9\ ]+$ ]] || die "--actors takes counts such as \"2 4 8\""; COUNTS="$2"; shift 2 ;;
    --hosts) [[ "${2:-}" =~ ^[0-9]+$ ]] || die "--hosts takes a count"; HOSTS="$2"; shift 2 ;;
    --learner-threads) [[ "${2:-}" =~ ^[1-9][0-9]?$ ]] || die "--learner-threads takes a whole number"; THREADS="$2"; shift 2 ;;
    --bin-dir) BIN="${2:-}"; shift 2 ;;
    -h | --help) sed -n 2,15p "$0"; exit 0 ;;
    *) die "unknown option \`$1\`" ;;
    esac
done
if [[ -z "$BIN" ]]; then
    (cd "$ROOT" && cargo build --release --quiet -p actor -p storage-daemon -p learner -p deploy)
    BIN="$ROOT/target/release"
fi

to_seconds() { date -d "$1" +%s.%N; }

BOUND=$("$BIN/learner" bench --threads "$THREADS" --reps 10 --json |
    awk '/"combined update"/ { found = 1 } found && /"per_s"/ { gsub(/[^0-9.]/, "", $2); print $2; exit }')
printf 'learner-alone bound (learner bench, %d thread(s)): %.1f updates/s\n\n' "$THREADS" "$BOUND"
printf '%7s %10s %10s %12s %10s %11s %14s %9s %7s\n' actors "warm-up s" updates/s "env steps/s" \
    frames/s "of bound" "learner busy" "infer ms" lag

# One table row from a finished run: its label, its log (the learner host's) and directory.
row() {
    local label=$1 log=$2 dir=$3 serving warm warmup ups steps busy lag infer share
    serving=$(grep -m1 '\[daemon\].*serving run' "$log" | awk '{print $2}')
    warm=$(grep -m1 '\[daemon\].*warm-up done' "$log" | awk '{print $2}')
    warmup=$(awk -v a="$(to_seconds "$serving")" -v b="$(to_seconds "$warm")" 'BEGIN { print b - a }')
    # learner.csv's columns by their header names, the rows after the first `skip`.
    read -r ups steps busy lag < <(awk -F, -v skip=2 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
        NR > 1 + skip && $c["episodes_per_s"] > 0 {
            n++; u += $c["episodes_per_s"]; s += $c["env_steps_per_s"]
            b += $c["episodes_per_s"] * $c["update_ms"] / 1000; l += $c["policy_lag_mean"] }
        END { if (n) printf "%.2f %.0f %.1f %.1f\n", u / n, s / n, 100 * b / n, l / n;
              else print "0 0 0 0" }' "$dir/learner.csv")
    infer=$(cat "${@:4}" "$log" | grep -o 'inference [0-9.]* ms/step' | awk '{ s += $2; n++ }
        END { if (n) printf "%.3f", s / n; else print "n/a" }')
    share=$(awk -v u="$ups" -v b="$BOUND" 'BEGIN { print 100 * u / b }')
    printf '%7s %10.1f %10.2f %12.0f %10.0f %10.0f%% %13.1f%% %9s %7.1f\n' "$label" "$warmup" "$ups" \
        "$steps" "$((${steps%.*} * 4))" "$share" "$busy" "$infer" "$lag"
}

for n in $COUNTS; do
    work=$(mktemp -d)
    "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors "$n" --learner-threads "$THREADS" \
        --updates 0 --wall-clock "${SECS}s" \
        --run-dir "$work/run" --prefix "bench$$-$n" --eval-episodes 1 >"$work/log" 2>&1 ||
        die "the run with $n actors failed (log: $work/log)"
    row "$n" "$work/log" "$work/run"
    rm -rf "$work"
done

if ((HOSTS > 0)); then
    printf '\n%d actors on this host against %d on an actor host (zenoh over loopback):\n' "$HOSTS" "$HOSTS"
    work=$(mktemp -d)
    "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors "$HOSTS" --learner-threads "$THREADS" \
        --updates 0 --wall-clock "${SECS}s" --run-dir "$work/run" --prefix "bench$$-local" \
        --eval-episodes 1 --no-dashboard >"$work/log" 2>&1 ||
        die "the run with $HOSTS local actors failed (log: $work/log)"
    row local "$work/log" "$work/run"
    port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors 0 --listen "$port" --learner-threads "$THREADS" \
        --updates 0 --wall-clock "${SECS}s" --run-dir "$work/remote" --prefix "bench$$-lh" \
        --eval-episodes 1 --no-dashboard >"$work/learner-host.log" 2>&1 &
    learner_host=$!
    "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors "$HOSTS" --connect "$port" \
        --prefix "bench$$-ah" >"$work/actor-host.log" 2>&1 &
    actor_host=$!
    wait "$learner_host" || die "the learner host's run failed (log: $work/learner-host.log)"
    kill -TERM "$actor_host"
    wait "$actor_host" || true
    row remote "$work/learner-host.log" "$work/remote" "$work/actor-host.log"
    rm -rf "$work"
fi

echo
"$BIN/actor" bench-ipc --seconds 5 --subscribers 20 --rounds 50
echo
"$BIN/bridge" bench --seconds 5
