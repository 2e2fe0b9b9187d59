#!/usr/bin/env bash
# The system benchmark: the whole run (daemon, learner, actors) for a fixed time at several actor
# counts, episodes per actor and learner gradient workers, next to the learner-alone bound of
# that worker count measured on the same machine just before; the same
# with --hosts N actors all on this host against all on an "actor host" (a second run.sh joined
# over zenoh on loopback); then the process boundary measured on its own (rollouts over shared
# memory against a Unix socket with bincode, the weights broadcast to 20 processes) and the
# bridge's (rollouts and the weights through two bridges against iceoryx2 alone).
#
#   deploy/bench.sh [--seconds 60] [--actors "2 4 8 20"] [--envs "1"] [--workers "1 .. cores"]
#                   [--hosts 2] [--learner-threads 1] [--bin-dir DIR]
#
# Each row is a fresh run.sh run of --seconds (warm-up included), for every actor count, --envs
# value and gradient-worker count (by default every count from 1 to the cores, so the table
# shows how the rate grows with them); rates are the means of learner.csv's rows after the
# first 10 s of training. "learner busy" is the share of one core's time the learner spent
# computing updates (K workers can fill K cores: up to K x 100 %), "lag" the mean policy lag and
# "stale" the mean gradient staleness, both in weight versions. --hosts 0 leaves the
# comparison of hosts out (it runs with the first worker count).
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
SECS=60
COUNTS="2 4 8 20"
ENVS="1"
WORKERS="$(seq -s ' ' 1 "$(nproc)")"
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
    --envs) [[ "${2:-}" =~ ^[0-9\ ]+$ ]] || die "--envs takes counts such as \"1 5\""; ENVS="$2"; shift 2 ;;
    --workers) [[ "${2:-}" =~ ^[0-9\ ]+$ ]] || die "--workers takes counts such as \"1 2\""; WORKERS="$2"; shift 2 ;;
    --hosts) [[ "${2:-}" =~ ^[0-9]+$ ]] || die "--hosts takes a count"; HOSTS="$2"; shift 2 ;;
    --learner-threads) [[ "${2:-}" =~ ^[1-9][0-9]?$ ]] || die "--learner-threads takes a whole number"; THREADS="$2"; shift 2 ;;
    --bin-dir) BIN="${2:-}"; shift 2 ;;
    -h | --help) sed -n 2,19p "$0"; exit 0 ;;
    *) die "unknown option \`$1\`" ;;
    esac
done
if [[ -z "$BIN" ]]; then
    "$ROOT/deploy/build.sh" bench
    BIN="$ROOT/target/release"
fi

to_seconds() { date -d "$1" +%s.%N; }

# The learner-alone bound of each worker count: K = 1 on --learner-threads threads, K > 1 with
# one thread per worker.
declare -A BOUND
for k in $WORKERS; do
    if ((k == 1)); then
        BOUND[1]=$("$BIN/learner" bench --threads "$THREADS" --reps 10 --json |
            awk '/"combined update"/ { found = 1 } found && /"per_s"/ { gsub(/[^0-9.]/, "", $2); print $2; exit }')
    else
        BOUND[$k]=$("$BIN/learner" bench --gradient-workers "$k" --rounds 1 --reps 10 --json |
            python3 -c 'import json, sys; print(json.load(sys.stdin)["gradient_workers"][0]["per_s"])')
    fi
    printf 'learner-alone bound, %d gradient worker(s)%s: %.1f updates/s\n' "$k" \
        "$( ((k == 1)) && echo ", $THREADS thread(s)")" "${BOUND[$k]}"
done
echo
printf '%7s %5s %8s %10s %10s %12s %10s %11s %14s %9s %7s %6s\n' actors envs workers "warm-up s" \
    updates/s "env steps/s" frames/s "of bound" "learner busy" "infer ms" lag stale

# One table row from a finished run: its label, its log (the learner host's) and directory.
row() {
    local label=$1 envs=$2 k=$3 log=$4 dir=$5 serving warm warmup ups steps busy lag stale infer share
    serving=$(grep -m1 '\[daemon\].*serving run' "$log" | awk '{print $2}')
    warm=$(grep -m1 '\[daemon\].*warm-up done' "$log" | awk '{print $2}')
    warmup=$(awk -v a="$(to_seconds "$serving")" -v b="$(to_seconds "$warm")" 'BEGIN { print b - a }')
    # learner.csv's columns by their header names, the rows after the first `skip`.
    read -r ups steps busy lag stale < <(awk -F, -v skip=2 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
        NR > 1 + skip && $c["episodes_per_s"] > 0 {
            n++; u += $c["episodes_per_s"]; s += $c["env_steps_per_s"]
            b += $c["episodes_per_s"] * $c["update_ms"] / 1000; l += $c["policy_lag_mean"]
            g += $c["gradient_staleness_mean"] }
        END { if (n) printf "%.2f %.0f %.1f %.1f %.2f\n", u / n, s / n, 100 * b / n, l / n, g / n;
              else print "0 0 0 0 0" }' "$dir/learner.csv")
    infer=$(cat "${@:6}" "$log" | grep -o 'inference [0-9.]* ms/step' | awk '{ s += $2; n++ }
        END { if (n) printf "%.3f", s / n; else print "n/a" }')
    share=$(awk -v u="$ups" -v b="${BOUND[$k]}" 'BEGIN { print 100 * u / b }')
    printf '%7s %5s %8s %10.1f %10.2f %12.0f %10.0f %10.0f%% %13.1f%% %9s %7.1f %6.2f\n' "$label" \
        "$envs" "$k" "$warmup" "$ups" "$steps" "$((${steps%.*} * 4))" "$share" "$busy" "$infer" \
        "$lag" "$stale"
}

# The learner's threads: --learner-threads for one worker, one per worker with more.
threads_of() { if (($1 == 1)); then echo "$THREADS"; else echo 1; fi; }

for n in $COUNTS; do
    for e in $ENVS; do
        for k in $WORKERS; do
            work=$(mktemp -d)
            "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors "$n" --envs "$e" --gradient-workers "$k" \
                --learner-threads "$(threads_of "$k")" --updates 0 --wall-clock "${SECS}s" \
                --run-dir "$work/run" --prefix "bench$$-$n-$e-$k" --eval-episodes 1 >"$work/log" 2>&1 ||
                die "the run with $n actors, --envs $e, $k worker(s) failed (log: $work/log)"
            row "$n" "$e" "$k" "$work/log" "$work/run"
            rm -rf "$work"
        done
    done
done

if ((HOSTS > 0)); then
    k=${WORKERS%% *}
    printf '\n%d actors on this host against %d on an actor host (zenoh over loopback), %d worker(s):\n' \
        "$HOSTS" "$HOSTS" "$k"
    work=$(mktemp -d)
    "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors "$HOSTS" --gradient-workers "$k" \
        --learner-threads "$(threads_of "$k")" --updates 0 --wall-clock "${SECS}s" \
        --run-dir "$work/run" --prefix "bench$$-local" --eval-episodes 1 --no-dashboard \
        >"$work/log" 2>&1 || die "the run with $HOSTS local actors failed (log: $work/log)"
    row local 1 "$k" "$work/log" "$work/run"
    port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors 0 --listen "$port" --gradient-workers "$k" \
        --learner-threads "$(threads_of "$k")" --updates 0 --wall-clock "${SECS}s" \
        --run-dir "$work/remote" --prefix "bench$$-lh" --eval-episodes 1 --no-dashboard \
        >"$work/learner-host.log" 2>&1 &
    learner_host=$!
    "$ROOT/deploy/run.sh" --bin-dir "$BIN" --actors "$HOSTS" --connect "$port" \
        --prefix "bench$$-ah" >"$work/actor-host.log" 2>&1 &
    actor_host=$!
    wait "$learner_host" || die "the learner host's run failed (log: $work/learner-host.log)"
    kill -TERM "$actor_host"
    wait "$actor_host" || true
    row remote 1 "$k" "$work/learner-host.log" "$work/remote" "$work/actor-host.log"
    rm -rf "$work"
fi

echo
"$BIN/actor" bench-ipc --seconds 5 --subscribers 20 --rounds 50
echo
"$BIN/bridge" bench --seconds 5
