#!/usr/bin/env bash
# Rerun every benchmark of reemc-walk, each beside its baseline, and write
# bench/results/*.json, the plots (*.png) and bench/results/summary.md.
#
#   bench/run_all.sh                      # full suite (300 s jitter run), about 8-10 minutes
#   JITTER_S=30 bench/run_all.sh          # shorter jitter run
#   BENCH_NICE=0 bench/run_all.sh         # default 19: a training run sharing the CPU keeps priority
#   SKIP_BUILD=1 / SKIP_CRITERION=1 / TRAIN_S=0 (skip the dedicated training measurement)
#   JITTER_ARGS="--fifo 50 --cpus 1 --lock-memory"   real-time settings of the jitter step's node
#                                         and floor (recorded in jitter.json: settings)
#   ONLY=jitter bench/run_all.sh          # only the steps named (space-separated), e.g. "e2e jitter"
#
# Needs: cargo, .venv with sim_bridge + reemc_train (pip install -e), unshare (root) for the
# DDS parts. Every step has a timeout; the first failing step stops the run with its name.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${PY:-$ROOT/.venv/bin/python}
R=${RESULTS:-$ROOT/bench/results}  # RESULTS=/tmp/x: write elsewhere (the committed results stay)
NICE=${BENCH_NICE:-19}
JITTER_S=${JITTER_S:-300}
TRAIN_S=${TRAIN_S:-20}
mkdir -p "$R/logs"
: > "$R/logs/reap.txt"
T0=$(date +%s)

# Every process a step starts carries REEMC_BENCH_STEP in its environment, whatever session or
# process group it moved to (the DDS helpers start their children in new sessions), so what a
# step leaves behind can be found and waited for before the next step times anything.
leftovers() {  # leftovers TAG: pids (and commands) of live processes whose environment has TAG
  local f pid
  for f in $(grep -lzx "REEMC_BENCH_STEP=$1" /proc/[0-9]*/environ 2>/dev/null); do
    pid=${f#/proc/}; pid=${pid%/environ}
    [ "$(awk '{print $3}' "/proc/$pid/stat" 2>/dev/null)" = Z ] && continue
    echo "$pid $(tr '\0' ' ' < "/proc/$pid/cmdline" 2>/dev/null | cut -c1-120)"
  done
}

reap() {  # reap NAME TAG: wait up to 20 s for the step's processes to end, then kill them
  local name=$1 tag=$2 left first i
  first=$(leftovers "$tag")
  left=$first
  for i in $(seq 200); do
    [ -z "$left" ] && break
    sleep 0.1
    left=$(leftovers "$tag")
  done
  # one line per step: what was still running when it ended (the next step's timing starts after)
  echo "$name: $( [ -z "$first" ] && echo 0 || echo "$first" | wc -l) processes left at its end$(
    [ -n "$first" ] && [ -z "$left" ] && echo ", gone after $(( i / 10 )).$(( i % 10 )) s")" >> "$R/logs/reap.txt"
  [ -z "$left" ] && return 0
  echo "!! step '$name' left processes running 20 s after it ended; killing them:" >&2
  echo "$left" | sed 's/^/     /' | tee -a "$R/logs/reap.txt" >&2
  echo "$left" | awk '{print $1}' | xargs -r kill -KILL 2>/dev/null || true
  sleep 0.5
}

step() {  # step NAME TIMEOUT_S CMD...
  local name=$1 to=$2; shift 2
  local t=$(date +%s) tag="$name-$$-$(date +%s%N)"
  if [ -n "${ONLY:-}" ] && [ "$name" != report ] && [[ " $ONLY " != *" $name "* ]]; then
    echo "== $name skipped (ONLY=$ONLY)"; return 0
  fi
  echo "== $name (timeout ${to}s) $(date +%H:%M:%S)"
  if ! REEMC_BENCH_STEP=$tag timeout --kill-after=10 "$to" nice -n "$NICE" "$@" \
      > >(tee "$R/logs/$name.out") 2>"$R/logs/$name.err"; then
    echo "!! step '$name' failed or timed out after $(( $(date +%s) - t )) s; see $R/logs/$name.err:" >&2
    tail -n 25 "$R/logs/$name.err" >&2
    reap "$name" "$tag"
    exit 1
  fi
  reap "$name" "$tag"
  echo "   $name: $(( $(date +%s) - t )) s"
}

[ -x "$PY" ] || { echo "no Python at $PY (create .venv and pip install -e sim_bridge -e training)" >&2; exit 1; }
command -v unshare >/dev/null || { echo "unshare missing (util-linux)" >&2; exit 1; }

if ! "$PY" -c "import onnx, onnxruntime" 2>/dev/null; then
  step pip_install 600 "$PY" -m pip install -q -r bench/requirements.txt
fi
if [ "${SKIP_BUILD:-0}" != 1 ]; then
  step build 1800 cargo build --release -p policy_node -p reemc_bench --bins --examples
fi

"$PY" - "$R/machine.json" "$NICE" <<'PYEOF'
import json, sys
sys.path.insert(0, "bench")
from common import machine
m = machine()
for line in open("/proc/cpuinfo"):
    k, _, v = line.partition(":")
    k, v = k.strip(), v.strip()
    if k == "cpu MHz": m.setdefault("cpu_mhz", float(v))
    if k == "cpu family": m.setdefault("cpu_family", v)
    if k == "model": m.setdefault("cpu_model_id", v)
m["nice"] = int(sys.argv[2])
json.dump(m, open(sys.argv[1], "w"), indent=1)
PYEOF
"$PY" - <<'PYEOF' > "$R/load_start.json"
import json, sys, time
sys.path.insert(0, "bench")
from common import LoadProbe
p = LoadProbe(); time.sleep(5); print(json.dumps(p.finish(), indent=1))
PYEOF

step export_onnx 120 "$PY" bench/export_onnx.py weights/random_init "$R/policy.onnx"
step mlp_rust 300 target/release/mlp_engines --policy weights/random_init --onnx "$R/policy.onnx" \
  --n 200000 --out "$R/mlp_rust.json" --samples "$R/mlp_rust.samples.json"
step mlp_python 300 "$PY" bench/mlp_python.py --policy weights/random_init --onnx "$R/policy.onnx" \
  --n 20000 --out "$R/mlp_python.json" --samples "$R/mlp_python.npz"
CRIT=--criterion; [ "${SKIP_CRITERION:-0}" = 1 ] && CRIT=
step node_examples 600 "$PY" bench/node_examples.py --n 300000 --out "$R/node_examples.json" $CRIT
step tick 300 target/release/tick_serialise --policy weights/random_init --n 200000 \
  --out "$R/tick.json" --samples "$R/tick.samples.json"
step e2e 400 "$PY" bench/dds_bench.py e2e --ticks 2000 --blocks 3 --out "$R/e2e.json"
# JITTER_ARGS: real-time settings for the node and its floor alike, e.g. "--fifo 50 --cpus 1 --lock-memory"
step jitter $(( JITTER_S + 150 )) "$PY" bench/dds_bench.py jitter --duration "$JITTER_S" --out "$R/jitter.json" \
  ${JITTER_ARGS:-}
step lockstep 400 "$PY" bench/dds_bench.py lockstep --sim-seconds 120 --out "$R/lockstep.json"
step training 300 "$PY" bench/training_throughput.py --run training/runs/reemc_walk_v1 \
  --seconds "$TRAIN_S" --out "$R/training.json"

"$PY" - "$R/machine.json" <<'PYEOF'
import json, os, sys
m = json.load(open(sys.argv[1])); m["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
s = json.load(open(sys.argv[1].replace("machine.json", "load_start.json")))
m["other_load_note"] = (f"{s['other_processes_cores']} cores busy in other processes over 5 s before "
    "the run (" + "; ".join(f"{b['cores']:.2f} {b['cmd'][:70]}" for b in s['busiest'][:3]) + ")")
json.dump(m, open(sys.argv[1], "w"), indent=1)
PYEOF
step report 120 "$PY" bench/report.py --results "$R"
echo "all benchmarks done in $(( $(date +%s) - T0 )) s; summary: $R/summary.md"
