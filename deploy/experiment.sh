#!/usr/bin/env bash
# The paper's experiments as one command: maps × methods × seeds, each a deploy/run.sh run,
# sequentially or a few at a time, then one summary (actor summary) per map and RESULTS.md.
#
#   deploy/experiment.sh --out DIR [--maps "studio-2n2h"] [--methods "gdan lsa"] [--seeds "1 2"]
#                        [--updates U] [--wall-clock T] [--parallel K] [--baseline gdan]
#                        [--actors N] [--bin-dir DIR] [-- extra run.sh options]
#
# A run that reached its budget is skipped, an interrupted one continued with --resume, so the
# same command finishes an experiment that was stopped. Runs land in DIR/<map>/<method>-seed<S>,
# the summaries in DIR/summary/<map>/ and DIR/RESULTS.md.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
die() {
    echo "experiment.sh: $*" >&2
    exit 2
}
MAPS="studio-2n2h"
METHODS="gdan lsa"
SEEDS="1 2"
UPDATES=30000
WALL=""
PARALLEL=1
BASELINE=gdan
ACTORS=""
OUT=""
BIN=""
EXTRA=()
while [[ $# -gt 0 ]]; do
    case "$1" in
    --out) OUT="${2:?--out needs a directory}"; shift 2 ;;
    --maps) MAPS="${2:?}"; shift 2 ;;
    --methods) METHODS="${2:?}"; shift 2 ;;
    --seeds) SEEDS="${2:?}"; shift 2 ;;
    --updates) UPDATES="${2:?}"; shift 2 ;;
    --wall-clock) WALL="${2:?}"; shift 2 ;;
    --parallel) [[ "${2:-}" =~ ^[1-9][0-9]*$ ]] || die "--parallel takes a count"; PARALLEL="$2"; shift 2 ;;
    --baseline) BASELINE="${2:?}"; shift 2 ;;
    --actors) ACTORS="${2:?}"; shift 2 ;;
    --bin-dir) BIN="${2:?}"; shift 2 ;;
    --) shift; EXTRA=("$@"); break ;;
    -h | --help) sed -n 2,11p "$0"; exit 0 ;;
    *) die "unknown option \`$1\` (see --help)" ;;
    esac
done
[[ -n "$OUT" ]] || die "--out is required"
[[ " $METHODS " == *" $BASELINE "* ]] || die "the baseline \`$BASELINE\` is not among the methods ($METHODS)"
if [[ -z "$BIN" ]]; then
    "$ROOT/deploy/build.sh" experiment || exit 2
    BIN="$ROOT/target/release"
fi
mkdir -p "$OUT"

one_run() {
    local map=$1 method=$2 seed=$3
    local dir="$OUT/$map/$method-seed$seed"
    local args=(--bin-dir "$BIN" --map "$map" --method "$method" --seed "$seed"
        --updates "$UPDATES" --run-dir "$dir" --prefix "x$$-${map//-/}-$method-$seed")
    [[ -n "$WALL" ]] && args+=(--wall-clock "$WALL")
    [[ -n "$ACTORS" ]] && args+=(--actors "$ACTORS")
    if [[ -f "$dir/finished" ]]; then
        echo "[experiment] $map $method seed $seed: finished earlier, skipped"
        return 0
    fi
    if ls "$dir"/checkpoints/checkpoint-*.safetensors >/dev/null 2>&1; then
        echo "[experiment] $map $method seed $seed: continuing the interrupted run"
        args+=(--resume)
    elif [[ -d "$dir" ]]; then
        rm -rf "$dir" # started but never checkpointed: nothing to keep
    fi
    mkdir -p "$OUT/logs"
    echo "[experiment] $map $method seed $seed: starting (log: $OUT/logs/$map-$method-seed$seed.log)"
    if "$ROOT/deploy/run.sh" "${args[@]}" "${EXTRA[@]}" >>"$OUT/logs/$map-$method-seed$seed.log" 2>&1; then
        echo "[experiment] $map $method seed $seed: done"
    else
        echo "[experiment] $map $method seed $seed: FAILED (see its log)"
        return 1
    fi
}

FAILED=0
running=0
for map in $MAPS; do
    for method in $METHODS; do
        for seed in $SEEDS; do
            one_run "$map" "$method" "$seed" &
            running=$((running + 1))
            if [[ "$running" -ge "$PARALLEL" ]]; then
                wait -n || FAILED=$((FAILED + 1))
                running=$((running - 1))
            fi
        done
    done
done
while [[ "$running" -gt 0 ]]; do
    wait -n || FAILED=$((FAILED + 1))
    running=$((running - 1))
done

dirs=()
for map in $MAPS; do
    for method in $METHODS; do
        for seed in $SEEDS; do
            [[ -f "$OUT/$map/$method-seed$seed/eval.csv" ]] && dirs+=("$OUT/$map/$method-seed$seed")
        done
    done
done
[[ ${#dirs[@]} -gt 0 ]] || die "no run has an evaluation to summarise"
"$BIN/actor" summary "${dirs[@]}" --baseline "$BASELINE" --out "$OUT/summary" \
    --markdown "$OUT/RESULTS.md" >/dev/null
echo "[experiment] summary: $OUT/RESULTS.md ($FAILED run(s) failed)"
[[ "$FAILED" -eq 0 ]]
