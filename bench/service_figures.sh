#!/usr/bin/env bash
# The service's figures (issue 13, docs/farm.md "The service: measured"): one run each of
#  1. figure 8 through `run` (embedded, 2 local workers of 1 thread) and through `serve` (2
#     workers of 1 thread): the farm's wall time from each report.json, and submit-to-done;
#  2. submit to first tile on a service whose workers are idle (the service's own log stamps);
#  3. the idle gap at a job boundary (status's "boundaries": last result of job A to first tile of
#     job B on each worker, 0 when B's tile went out while it was still busy);
#  4. the recovery after a SIGKILL of the manager: from the restart to the resumed job's first
#     tile, and to its end.
# Usage: bench/service_figures.sh [BUILD_BIN_DIR] (default build/bin). Prints one line a figure.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bin="${1:-$root/build/bin}"
work="$(mktemp -d /tmp/solidfarm-service-figures.XXXXXX)"
trap 'kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$work"' EXIT
port=$((20000 + RANDOM % 20000))
to="tcp://127.0.0.1:$port"
master="$bin/solidfarm-master"
worker="$bin/solidfarm-worker"
json() { python3 -c "import json,sys; d=json.load(open('$1')); print($2)"; }
stamp() { python3 -c "import sys,datetime; print(datetime.datetime.strptime(sys.argv[1], '%Y-%m-%d %H:%M:%S.%f').timestamp())" "$1"; }
# When job $2's first tile went out, Unix seconds: the log's "job $2 (...) on the farm" line (its
# last, after a restart) plus the earliest dispatch in the job's report.json (seconds since then).
# The service logs at info level: a debug line a tile would tax the service against `run`.
first_dispatch() {
  local line; line=$(grep "job $2 (.*) on the farm" "$1" | tail -1 | sed -E 's/^\[([^]]*)\].*/\1/')
  python3 -c "import json,sys; r=json.load(open(sys.argv[2])); print(float(sys.argv[1]) + min(a['dispatch'] for v in r['variants'] for a in v['attempts']))" "$(stamp "$line")" "$3"
}

median() { python3 -c "import statistics,sys; print(f'{statistics.median(map(float, sys.argv[1:])):.4f}')" "$@"; }
SPDLOG_LEVEL=info "$master" serve --state "$work/state" --bind "$to" --no-charts \
  >/dev/null 2>"$work/serve.log" &
serve=$!
"$worker" --connect "$to" --threads 1 2>"$work/w1.log" &
"$worker" --connect "$to" --threads 1 2>"$work/w2.log" &
sleep 1.5  # the workers connect and sit idle
# Figure 8 through `run` (embedded, 2 local workers x 1 thread) and through the service (2
# workers x 1 thread), alternately, 5 times each: the machine is noisy, the ratio is of medians.
runs=() serves=() ratios=() firsts=()
for rep in 1 2 3 4 5; do
  "$master" run "$root/jobs/figure8.toml" --out "$work/run$rep" --local-workers 2 \
    --worker-threads 1 --no-charts >/dev/null 2>"$work/run$rep.log"
  r=$(json "$work/run$rep/report.json" "d['farm']['wall_seconds']")
  t0=$(date +%s.%N)
  id=$("$master" submit "$root/jobs/figure8.toml" --to "$to")
  "$master" wait "$id" --to "$to" 2>/dev/null >/dev/null
  t1=$(date +%s.%N)
  s=$(json "$work/state/jobs/$id/report.json" "d['farm']['wall_seconds']")
  fd=$(first_dispatch "$work/serve.log" "$id" "$work/state/jobs/$id/report.json")
  echo "rep $rep: run farm wall $r s; serve farm wall $s s, submit to done $(python3 -c "print(f'{$t1-$t0:.3f}')") s, submit (client started) to first tile $(python3 -c "print(f'{($fd-$t0)*1e3:.1f}')") ms"
  runs+=("$r"); serves+=("$s"); ratios+=("$(python3 -c "print($s/$r)")")
  firsts+=("$(python3 -c "print(($fd-$t0)*1e3)")")
done
echo "figure 8 farm wall, medians of 5: run $(median "${runs[@]}") s, serve $(median "${serves[@]}") s; serve/run $(median "${ratios[@]}") (median of the 5 ratios)"
echo "submit to first tile, median of 5: $(median "${firsts[@]}") ms"

echo "# a job boundary: two different jobs queued back to back"
a=$("$master" submit "$root/jobs/figure7.toml" --to "$to")
b=$("$master" submit "$root/jobs/figure5.toml" --to "$to")
"$master" wait "$b" --to "$to" 2>/dev/null >/dev/null
"$master" wait "$a" --to "$to" 2>/dev/null >/dev/null
"$master" status --to "$to" --json > "$work/status.json"
python3 - "$work/status.json" "$a" "$b" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); a, b = int(sys.argv[2]), int(sys.argv[3])
for x in s["boundaries"]:
    if x["from"] == a and x["to"] == b:
        print(f"idle gap job {a} -> job {b} on {x['worker']}: {x['gap_seconds']*1e3:.1f} ms")
PY

echo "# recovery after a SIGKILL of the manager, mid-job"
c=$("$master" submit "$root/jobs/figure8.toml" --to "$to" --priority 1)
while [ "$(ls "$work/state/jobs/$c/tiles" 2>/dev/null | wc -l)" -lt 40 ]; do sleep 0.01; done
kill -9 $serve; wait $serve 2>/dev/null || true
kept=$(ls "$work/state/jobs/$c/tiles" | grep -c '\.result$')
t0=$(date +%s.%N)
SPDLOG_LEVEL=info "$master" serve --state "$work/state" --bind "$to" --no-charts \
  >/dev/null 2>"$work/serve2.log" &
serve=$!
"$master" wait "$c" --to "$to" 2>/dev/null >/dev/null
t1=$(date +%s.%N)
fd=$(first_dispatch "$work/serve2.log" "$c" "$work/state/jobs/$c/report.json")
echo "killed with $kept tiles on disk; restart to first tile $(python3 -c "print(f'{$fd-$t0:.2f}')") s (the workers say READY again once the new connection's handshake is done); restart to done $(python3 -c "print(f'{$t1-$t0:.2f}')") s"
grep -m1 "resume: kept" "$work/serve2.log" | sed -E 's/^.*\] //'
kill -TERM $serve; wait $serve 2>/dev/null || true
