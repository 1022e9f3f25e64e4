#!/usr/bin/env bash
# Runs a job on a farm of network-namespace hosts on this machine: one master host and N worker
# hosts on a bridge, addresses in 198.18.0.0/15 (the project's test range), the master bound beyond
# loopback with --insecure (the hosts exist only inside this machine). Removes every namespace,
# veth and bridge it made, whatever happens. Root only.
#   bench/netns_farm.sh JOB.toml OUT_DIR [WORKERS] [THREADS_PER_WORKER]
# RATE=1gbit (any tc rate) shapes each host's link to that rate with a token bucket, so that a
# studio's network, where a tile's bytes take time on the wire, can be measured on one machine.
set -euo pipefail
job=$1 out=$2 workers=${3:-2} threads=${4:-1}
bin=$(cd "$(dirname "$0")/.." && pwd)/build/bin
tag="sfb$$"
bridge="${tag}br"
hosts=(master)
for i in $(seq 1 "$workers"); do hosts+=("w$i"); done

cleanup() {
  for h in "${hosts[@]}"; do ip netns del "${tag}-$h" 2>/dev/null || true; done
  ip link del "$bridge" 2>/dev/null || true
}
trap cleanup EXIT

ip link add "$bridge" type bridge
ip link set "$bridge" up
n=1
for h in "${hosts[@]}"; do
  ns="${tag}-$h"
  ip netns add "$ns"
  ip link add "${tag}v$n" type veth peer name "${tag}p$n"
  ip link set "${tag}p$n" netns "$ns"
  ip link set "${tag}v$n" master "$bridge" up
  ip -n "$ns" addr add "198.18.0.$n/24" dev "${tag}p$n"
  ip -n "$ns" link set "${tag}p$n" up
  ip -n "$ns" link set lo up
  if [[ -n ${RATE:-} ]]; then
    ip netns exec "$ns" tc qdisc add dev "${tag}p$n" root tbf rate "$RATE" burst 64kb latency 50ms
  fi
  n=$((n + 1))
done

ip netns exec "${tag}-master" "$bin/solidfarm-master" run "$job" --out "$out" \
  --bind tcp://198.18.0.1:5555 --local-workers 0 --insecure --wait-for-workers "$workers" &
master=$!
pids=()
for i in $(seq 1 "$workers"); do
  ip netns exec "${tag}-w$i" "$bin/solidfarm-worker" --connect tcp://198.18.0.1:5555 \
    --threads "$threads" > "$out.w$i.log" 2>&1 &
  pids+=($!)
done
status=0
wait "$master" || status=$?
for p in "${pids[@]}"; do wait "$p" || true; done
exit $status
