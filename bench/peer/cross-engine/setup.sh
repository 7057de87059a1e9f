#!/usr/bin/env bash
# The peers of `liquids bench cross-engine`, in a venv of their own (never a dependency of the
# product or its tests): Mitsuba 3 (the foreign renderer) and SPlisHSPlasH (the foreign solver).
#
#   bash bench/peer/cross-engine/setup.sh [VENV]      (default /var/tmp/liquids-peers)
#
# then `liquids bench cross-engine --python VENV/bin/python ...` (that path is its default).
set -euo pipefail
venv="${1:-/var/tmp/liquids-peers}"
py="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
  "$py" -m venv "$venv"
fi
"$venv/bin/pip" install -q --upgrade pip
"$venv/bin/pip" install -q "mitsuba==3.9.1" "pysplishsplash==2.19.0" numpy
# pysplishsplash's wheel bundles a libGLdispatch that crashes against Debian's libGLX at
# import; splishsplash_pour.py preloads the system one itself. Check both import.
LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0 "$venv/bin/python" -c \
  "import mitsuba, pysplishsplash; print('mitsuba', mitsuba.__version__, '+ pysplishsplash: ok')"
echo "peers ready: --python $venv/bin/python"
