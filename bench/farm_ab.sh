#!/usr/bin/env bash
# An alternated A/B of builds on the farm (docs/farm.md "The ninth session"): each round runs
# `solidfarm-master run JOB` once with each build's binaries, in turn, so that every build meets
# the same phases of a noisy machine; then prints, per build, the medians of report.json's
# `dispatch_wall_seconds` and of the whole process's wall time, with every value sorted.
#
# Usage: bench/farm_ab.sh JOB ROUNDS DIR [DIR...]
#   each DIR holds a build's solidfarm-master and solidfarm-worker (copy build/bin's two files
#   there before changing the code). The runs use the embedded default: 2 local workers of 1
#   thread, waiting for both, no charts.
#
# On the project's 2-vCPU VM, sets of ten to fourteen rounds disagreed with each other by 1-2 %:
# take twenty rounds before believing a difference of that size, and prefer farm_bench's ratios
# (which time one process beside each run) for the issue's targets.
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,16p' "$0" >&2
  exit 2
fi
job="$1"
rounds="$2"
shift 2
work="$(mktemp -d /tmp/solidfarm-farm-ab.XXXXXX)"
trap 'rm -rf "$work"' EXIT
for dir in "$@"; do
  [ -x "$dir/solidfarm-master" ] && [ -x "$dir/solidfarm-worker" ] ||
    { echo "$dir: no solidfarm-master and solidfarm-worker there" >&2; exit 2; }
done
for ((round = 0; round < rounds; ++round)); do
  for dir in "$@"; do
    out="$work/out"
    rm -rf "$out"
    start=$(date +%s%N)
    "$dir/solidfarm-master" run "$job" --out "$out" --local-workers 2 --worker-threads 1 \
      --wait-for-workers 2 --no-charts > "$work/log" 2>&1 ||
      { echo "$dir: the run failed:" >&2; tail -5 "$work/log" >&2; exit 1; }
    end=$(date +%s%N)
    python3 -c "import json,sys; r=json.load(open(sys.argv[1])); \
print(sys.argv[2], r['farm']['dispatch_wall_seconds'] * 1e3, (int(sys.argv[4]) - int(sys.argv[3])) / 1e6)" \
      "$out/report.json" "$dir" "$start" "$end" >> "$work/times"
  done
  printf '\rround %d of %d' $((round + 1)) "$rounds" >&2
done
echo >&2
python3 - "$work/times" <<'EOF'
import collections, statistics, sys
dispatch, whole = collections.defaultdict(list), collections.defaultdict(list)
for line in open(sys.argv[1]):
    build, d, w = line.rsplit(None, 2)
    dispatch[build].append(float(d))
    whole[build].append(float(w))
for build in dispatch:
    print(f"{build}: dispatch median {statistics.median(dispatch[build]):.1f} ms, "
          f"whole process median {statistics.median(whole[build]):.1f} ms")
    print("  dispatch", " ".join(f"{x:.1f}" for x in sorted(dispatch[build])))
    print("  whole   ", " ".join(f"{x:.1f}" for x in sorted(whole[build])))
EOF
