#!/usr/bin/env bash
# ViZDoom, the engine the paper measured in, beside the built-in simulator; nothing system-wide.
#
#   deploy/vizdoom.sh setup    a venv at .vizdoom/venv (ignored by git) with the vizdoom package
#                              (1.3.2, a self-contained wheel from PyPI that ships Freedoom) and numpy
#   deploy/vizdoom.sh export   our seven maps as ViZDoom scenarios (<map>.wad, <map>.cfg) in
#                              .vizdoom/scenarios, with the release build's `actor export-vizdoom`
#
# The actor writes a map's scenario itself when it plays in ViZDoom (`--env vizdoom`); `export`
# is for looking at them, or for loading them in ViZDoom by hand.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
DIR="$ROOT/.vizdoom"
VIZDOOM_VERSION=1.3.2
die() {
    echo "vizdoom.sh: $*" >&2
    exit 2
}
case "${1:-}" in
setup)
    command -v python3 >/dev/null || die "python3 is not installed"
    if [[ ! -x "$DIR/venv/bin/python" ]]; then
        python3 -m venv "$DIR/venv" || die "python3 -m venv failed (on Debian: apt-get install python3-venv)"
    fi
    "$DIR/venv/bin/pip" install --quiet "vizdoom==$VIZDOOM_VERSION" numpy
    "$DIR/venv/bin/python" -c 'import vizdoom; print("vizdoom.sh: ViZDoom", vizdoom.__version__, "in '"$DIR/venv"'")'
    ;;
export)
    "$ROOT/deploy/build.sh" run >/dev/null
    "$ROOT/target/release/actor" export-vizdoom --out "$DIR/scenarios"
    ;;
-h | --help | "") sed -n 2,11p "$0" ;;
*) die "unknown command \`$1\` (setup or export)" ;;
esac
