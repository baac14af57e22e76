#!/usr/bin/env bash
# The one place PeriGrain's dependencies are installed (Debian 12 packages only).
# Called by .ci/run and by the README's Quick start. Idempotent; needs root (or sudo).
# PERIGRAIN_WITH_PARAVIEW=1 also installs ParaView (pvbatch, ~450 MB) and a virtual X
# server for it: the slow-tier test that opens fields.xmf in ParaView's XDMF readers.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  g++ clang libomp-14-dev libclang-rt-14-dev
  libopenmpi-dev openmpi-bin
  libeigen3-dev libsuitesparse-dev
  libhdf5-dev libhdf5-openmpi-dev hdf5-tools
  libbenchmark-dev googletest libgtest-dev libgmock-dev
  libtomlplusplus-dev libcli11-dev nlohmann-json3-dev libfmt-dev libspdlog-dev
  python3 python3-matplotlib python3-numpy python3-h5py python3-pandas python3-meshio
)
if [ "${PERIGRAIN_WITH_PARAVIEW:-0}" = "1" ]; then
  PACKAGES+=(paraview python3-paraview xvfb xauth)
fi

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install_deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" </dev/null
