#!/usr/bin/env bash
# Installs every Debian package solidfarm needs to build, test, benchmark and report.
# This is the only list of them. Idempotent: when everything is installed it only checks, and
# returns in well under a second.
set -euo pipefail

packages=(
  # build
  build-essential cmake ninja-build pkg-config clang clang-format libclang-rt-14-dev
  # core libraries
  libembree-dev libopenexr-dev libtbb-dev libpng-dev
  libfreetype-dev fonts-dejavu-core
  libzmq3-dev cppzmq-dev libmsgpack-cxx-dev libsqlite3-dev libxxhash-dev
  libspdlog-dev libfmt-dev libtomlplusplus-dev libcli11-dev nlohmann-json3-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev iproute2
  # reports: charts
  python3 python3-matplotlib python3-numpy
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

echo "install-deps: installing ${missing[*]}" >&2
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
