#!/usr/bin/env bash
# The one build line of every script here: the release binaries of the four packages a run
# starts (actor, storage-daemon, learner, deploy), always the same set in the same way.
# Cargo resolves features per set of packages, so a narrower line (`-p deploy --bin
# dashboard` alone) compiles a second copy of the dependencies; the tests' helper
# (tests/src/lib.rs) builds this same set.
#
#   deploy/build.sh WHO    (WHO names the script in its lines: run, dashboard, ...)
#
# Says "building" when a source is newer than the last build (or there is none), then builds;
# exits 2 with one line when the build fails.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
who="${1:-build}"
newest="$ROOT/target/release/supervisor"
changed=""
if [[ ! -x "$newest" ]]; then
    changed="no build yet: about ten minutes on two cores"
elif [[ -n "$(find "$ROOT" -path "$ROOT/target" -prune -o -path "$ROOT/.git" -prune -o \
    \( -name '*.rs' -o -name Cargo.toml -o -name Cargo.lock -o -name '*.html' \) \
    -newer "$newest" -print -quit)" ]]; then
    changed="the sources changed since the last build"
fi
[[ -n "$changed" ]] && echo "[$who] building the binaries (release; $changed)"
(cd "$ROOT" && cargo build --release --quiet -p actor -p storage-daemon -p learner -p deploy) || {
    echo "$who: the build failed" >&2
    exit 2
}
