#!/usr/bin/env bash
# The README's ParaView instructions, headless: the default run's fields.xmf opened in
# ParaView's three XDMF readers by pvbatch (check_fields.py), every step loaded and
# compared with fields.h5, the damage rendered to a PNG.
#   run_pvbatch.sh PERIGRAIN_BIN WORK_DIR      (exit 77 = skipped: no pvbatch)
set -euo pipefail
bin=$1 work=$2
if ! command -v pvbatch > /dev/null; then
  echo "paraview_fields: SKIPPED: pvbatch not found (PERIGRAIN_WITH_PARAVIEW=1 bash ci/install_deps.sh installs it)"
  exit 77
fi
# Debian's pvbatch runs the system Python: ParaView's modules and h5py must be there.
if ! /usr/bin/python3 -c "import paraview, h5py" 2> /dev/null; then
  echo "paraview_fields: SKIPPED: /usr/bin/python3 lacks the paraview or h5py module (Debian: python3-paraview," \
       "python3-h5py; PERIGRAIN_WITH_PARAVIEW=1 bash ci/install_deps.sh installs them)"
  exit 77
fi
rm -rf "$work" && mkdir -p "$work"
# The embedded default scene, as the README's instructions open it (every snapshot).
"$bin" run --out "$work/run" --quiet --no-figures
script=$(dirname "$0")/check_fields.py
# Debian's pvbatch renders through GLX: without a display, a virtual one.
if [ -z "${DISPLAY:-}" ] && command -v xvfb-run > /dev/null; then
  xvfb-run -a -s "-screen 0 1024x768x24" pvbatch "$script" "$work/run" "$work"
else
  pvbatch "$script" "$work/run" "$work"
fi
