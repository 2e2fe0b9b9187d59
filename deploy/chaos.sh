#!/usr/bin/env bash
# The chaos soak: a two-host L-SA run on Studio-2N2H (a learner host with two actors that
# listens, an actor host with two more that connects to it on 127.0.0.1), trained for
# --minutes while one process of the run, drawn at random (an actor of either host, the storage
# daemon, the learner, the evaluator, or either host's bridge), is killed with SIGKILL every
# 20 to 40 s. Then it checks and prints what the README's reliability section reports:
#
#   - the run reached its budget and stopped cleanly (exit 0, a final checkpoint and snapshot);
#   - restarts per kind of process, as the supervisors logged them;
#   - learner updates lost per learner kill (its updates at the kill, less the checkpoint it
#     resumed from) and goal states lost per daemon kill (held at its last report before the
#     kill, less what it restored), against the checkpoint and snapshot intervals;
#   - goal states stored twice (an actor's episode twice in the final snapshot), and how many
#     stacks repeat another's (different episodes can end on the same frames);
#   - the run's resident memory and its shared-memory files early and at the end;
#   - no process and no shared-memory file left behind once both hosts have stopped.
#
#   deploy/chaos.sh [--minutes 15] [--out DIR] [--seed S] [--bin-dir DIR]
#
# Not part of CI: it needs the machine to itself for its duration. Exit status 0 only if
# every check passes; the table goes to stdout and DIR/chaos.md, each kill to DIR/kills.csv.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
die() {
    echo "chaos.sh: $*" >&2
    exit 2
}
MINUTES=15
OUT=""
SEED=1
BIN=""
while [[ $# -gt 0 ]]; do
    case "$1" in
    --minutes) [[ "${2:-}" =~ ^[1-9][0-9]*$ ]] || die "--minutes takes a whole number"; MINUTES="$2"; shift 2 ;;
    --out) OUT="${2:?--out needs a directory}"; shift 2 ;;
    --seed) [[ "${2:-}" =~ ^[0-9]+$ ]] || die "--seed takes a number"; SEED="$2"; shift 2 ;;
    --bin-dir) BIN="${2:?--bin-dir needs a directory}"; shift 2 ;;
    -h | --help) sed -n 2,20p "$0"; exit 0 ;;
    *) die "unknown option \`$1\` (see --help)" ;;
    esac
done
if [[ -z "$BIN" ]]; then
    "$ROOT/deploy/build.sh" chaos || exit 2
    BIN="$ROOT/target/release"
fi
[[ -x "$BIN/supervisor" ]] || die "no supervisor binary in $BIN"
OUT="${OUT:-$ROOT/runs/chaos-$(date +%Y%m%d-%H%M%S)}"
[[ -e "$OUT/run" ]] && die "$OUT already holds a soak; choose another --out"
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
RUN="$OUT/run"
HERE="chaosl$$"
THERE="chaosa$$"
PORT=$((20000 + RANDOM % 20000))
while (echo >"/dev/tcp/127.0.0.1/$PORT") 2>/dev/null; do PORT=$((PORT + 1)); done
RANDOM=$SEED

say() { echo "[chaos] $*"; }

# The run's processes: the supervisors' children, as "pid kind" lines.
children() {
    local host pid
    for host in learner-host actor-host; do
        pid=${SUPERVISOR[$host]}
        ps -o pid=,args= --ppid "$pid" 2>/dev/null | while read -r child args; do
            case "$args" in
            */actor\ run*) echo "$child actor@$host" ;;
            */actor\ eval*) echo "$child evaluator" ;;
            */storage-daemon\ run*) echo "$child daemon" ;;
            */learner\ run*) echo "$child learner" ;;
            */bridge\ *) echo "$child bridge@$host" ;;
            esac
        done
    done
}
# Resident memory of the run's processes in MB, and its shared-memory files (count, MB).
resident_mb() {
    local total=0 pid kb
    for pid in $(children | cut -d' ' -f1) "${SUPERVISOR[@]}"; do
        kb=$(awk '/^VmRSS:/ {print $2}' "/proc/$pid/status" 2>/dev/null || echo 0)
        total=$((total + ${kb:-0}))
    done
    echo $((total / 1024))
}
shm_files() {
    find /dev/shm /tmp/iceoryx2 \( -name "*$HERE*" -o -name "*$THERE*" \) -type f \
        -printf '%s\n' 2>/dev/null | awk '{n++; s+=$1} END {printf "%d %.0f\n", n, s/1e6}'
}
# The learner's updates: the last row of learner.csv; the newest checkpoint's updates.
# The second-to-last row: the last may be half written.
updates_now() { tail -n 2 "$RUN/learner.csv" 2>/dev/null | head -n 1 | cut -d, -f2; }
newest_checkpoint() {
    local newest
    newest=$(ls "$RUN/checkpoints" 2>/dev/null | grep -E '^checkpoint-[0-9]+\.safetensors$' | tail -n 1)
    [[ -n "$newest" ]] && echo $((10#$(echo "$newest" | tr -dc 0-9))) || echo 0
}
# Goal states the daemon held at its last report (storage.csv), and that report's age in s.
daemon_held() {
    tail -n 2 "$RUN/storage.csv" 2>/dev/null | head -n 1 | awk -F, -v now="$(date +%s.%N)" \
        '{printf "%s %.1f\n", $3, now - $1}'
}

declare -A SUPERVISOR
say "learner host on tcp/127.0.0.1:$PORT, ${MINUTES} min, seed $SEED, files in $OUT"
"$BIN/supervisor" --bin-dir "$BIN" --map studio-2n2h --method lsa --seed "$SEED" --actors 2 \
    --listen "tcp/127.0.0.1:$PORT" --updates 0 --wall-clock "${MINUTES}m" --eval-episodes 100 \
    --no-dashboard --run-dir "$RUN" --prefix "$HERE" >"$OUT/learner-host.log" 2>&1 &
SUPERVISOR[learner-host]=$!
cleanup() {
    local pid
    for pid in "${SUPERVISOR[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
}
trap cleanup EXIT
for _ in $(seq 1 120); do
    grep -q "listening on tcp/127.0.0.1" "$OUT/learner-host.log" 2>/dev/null && break
    sleep 1
done
grep -q "listening on tcp/127.0.0.1" "$OUT/learner-host.log" ||
    die "the learner host did not listen (see $OUT/learner-host.log)"
"$BIN/supervisor" --bin-dir "$BIN" --map studio-2n2h --actors 2 --connect "tcp/127.0.0.1:$PORT" \
    --prefix "$THERE" >"$OUT/actor-host.log" 2>&1 &
SUPERVISOR[actor-host]=$!

# Kill something every 20–40 s while the learner host runs.
echo "seconds,kind,pid,learner_updates,checkpoint,daemon_held,report_age_s" >"$OUT/kills.csv"
started=$(date +%s)
early_rss="" early_shm="" late_rss="" late_shm=""
while kill -0 "${SUPERVISOR[learner-host]}" 2>/dev/null; do
    sleep $((20 + RANDOM % 21))
    kill -0 "${SUPERVISOR[learner-host]}" 2>/dev/null || break
    # Near the end the supervisors are stopping the run: killing then tests the stop, not the
    # restarts, and would make "stopped cleanly" a matter of luck.
    (($(date +%s) - started > MINUTES * 60 - 30)) && continue
    late_rss=$(resident_mb)
    late_shm=$(shm_files)
    [[ -z "$early_rss" ]] && early_rss=$late_rss early_shm=$late_shm
    mapfile -t procs < <(children)
    ((${#procs[@]} > 0)) || continue
    pick=${procs[RANDOM % ${#procs[@]}]}
    pid=${pick%% *}
    kind=${pick#* }
    line="$(($(date +%s) - started)),$kind,$pid,$(updates_now),$(newest_checkpoint),$(daemon_held | tr ' ' ,)"
    kill -KILL "$pid" 2>/dev/null || continue
    echo "$line" >>"$OUT/kills.csv"
    say "killed $kind (pid $pid) at $(($(date +%s) - started)) s"
done
set +e
wait "${SUPERVISOR[learner-host]}"
learner_status=$?
set -e
kill -TERM "${SUPERVISOR[actor-host]}" 2>/dev/null || true
wait "${SUPERVISOR[actor-host]}" 2>/dev/null || true
trap - EXIT
sleep 1

left_procs=$(pgrep -f -- "--prefix ($HERE|$THERE)" | wc -l || true)
left_shm=$(shm_files)
snapshot_json=$("$BIN/storage-daemon" inspect "$RUN" --json 2>&1 || true)
python3 - "$OUT" "$learner_status" "$early_rss $late_rss" "$early_shm $late_shm" "$left_procs" \
    "$left_shm" "$MINUTES" "$snapshot_json" <<'EOF'
import csv, json, os, re, sys
out, status, rss, shm, left_procs, left_shm, minutes, snap = sys.argv[1:9]
rss, shm = rss.split(), shm.split()
run = os.path.join(out, "run")
kills = list(csv.DictReader(open(os.path.join(out, "kills.csv"))))
logs = {h: open(os.path.join(out, f"{h}.log"), errors="replace").read()
        for h in ("learner-host", "actor-host")}
checks = []
def check(name, ok, detail):
    checks.append((name, ok, detail))

# The run's end.
log = logs["learner-host"]
clean = status == "0" and "stopping: wall-clock budget" in log
check("reached its budget, stopped cleanly", clean,
      f"learner host exit {status}; " + ("wall-clock budget reached" if clean else "see learner-host.log"))
ckpts = sorted(f for f in os.listdir(os.path.join(run, "checkpoints")) if f.endswith(".safetensors"))
last_rows = open(os.path.join(run, "learner.csv")).read().strip().splitlines()
final_updates = int(last_rows[-1].split(",")[1]) if len(last_rows) > 1 else 0
last_ckpt = int(re.sub(r"\D", "", ckpts[-1])) if ckpts else 0
check("a final checkpoint at the stop", last_ckpt >= final_updates > 0,
      f"checkpoint {last_ckpt}, learner.csv's last row at {final_updates}")

# Restarts per kind, as the supervisors said them, against the kills.
said = {
    "learner": len(re.findall(r"\[run\] the learner exited with", log)),
    "daemon": len(re.findall(r"\[run\] the storage daemon exited with", log)),
    "evaluator": len(re.findall(r"\[run\] the evaluator exited with", log)),
    "bridge@learner-host": len(re.findall(r"\[run\] the bridge to actor hosts exited with", log)),
    "actor@learner-host": len(re.findall(r"\[run\] actor \d+ exited with", log)),
    "actor@actor-host": len(re.findall(r"\[run\] actor \d+ exited with", logs["actor-host"])),
    "bridge@actor-host": len(re.findall(r"\[run\] the bridge exited with", logs["actor-host"])),
}
rows = []
for kind, restarts in said.items():
    killed = sum(1 for k in kills if k["kind"] == kind)
    rows.append((kind, killed, restarts))
check("every kill restarted", all(r >= k for _, k, r in rows),
      ", ".join(f"{k}: {n} killed, {r} restarted" for k, n, r in rows))

# Learner updates lost per learner kill; goal states lost per daemon kill.
lost_updates = [int(k["learner_updates"] or 0) - int(k["checkpoint"] or 0)
                for k in kills if k["kind"] == "learner"]
# What each restarted daemon began with: its "restored N goal states" line, or none (no
# snapshot yet) if its first report comes first.
restored, lines_after = [], log.splitlines()
for i, line in enumerate(lines_after):
    if "[run] the storage daemon exited with" not in line:
        continue
    for later in lines_after[i + 1:]:
        m = re.search(r"^\[daemon\].*restored (\d+) goal states", later)
        if m:
            restored.append(int(m.group(1)))
            break
        if re.search(r"^\[daemon\].* goal states.* · updates ", later):
            restored.append(0)
            break
held = [int(k["daemon_held"] or 0) for k in kills if k["kind"] == "daemon"]
lost_goals = [h - r for h, r in zip(held, restored)]
run_json = json.load(open(os.path.join(run, "run.json")))
every = run_json.get("checkpoint_every", 5000)
check("every daemon restart accounted for", len(restored) == len(held),
      f"{len(held)} daemon kills, {len(restored)} restarts found in the log")
check("no learner update lost beyond a checkpoint interval",
      all(0 <= u <= every for u in lost_updates),
      f"per learner kill: {lost_updates} (checkpoint every {every})")

try:
    snap = json.loads(snap)
    dup = snap["duplicates"]
    check("no goal state stored twice", dup == 0,
          f"{dup} of {snap['goal_states']} are an actor's episode again; "
          f"{snap['identical_stacks']} have another's stack (episodes that ended alike)")
except (json.JSONDecodeError, KeyError):
    check("no goal state stored twice", False, f"storage-daemon inspect: {snap.strip()[:200]}")
check("nothing left behind", left_procs == "0" and left_shm.split()[0] == "0",
      f"{left_procs} processes, {left_shm.split()[0]} shared-memory files of the run")

lines = [f"# Chaos soak: {minutes} min, {len(kills)} kills, {final_updates} updates", "",
         "| process | killed | restarted |", "|---|---|---|"]
lines += [f"| {k} | {n} | {r} |" for k, n, r in rows]
lines += ["", "| measure | value |", "|---|---|",
          f"| learner updates lost per learner kill | {lost_updates} (checkpoint every {every}) |",
          f"| goal states lost per daemon kill | {lost_goals} (snapshot every 60 s) |",
          f"| resident memory of the run's processes, first kill → last (MB) | {rss[0]} → {rss[-1]} |",
          f"| shared-memory files of the run, first kill → last (count, MB) | {shm[0]}, {shm[1]} → {shm[-2]}, {shm[-1]} |",
          f"| left behind: processes, shared-memory files | {left_procs}, {left_shm.split()[0]} |",
          "", "| check | result | detail |", "|---|---|---|"]
lines += [f"| {n} | {'pass' if ok else 'FAIL'} | {d} |" for n, ok, d in checks]
text = "\n".join(lines) + "\n"
open(os.path.join(out, "chaos.md"), "w").write(text)
print(text)
sys.exit(0 if all(ok for _, ok, _ in checks) else 1)
EOF
