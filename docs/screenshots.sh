#!/usr/bin/env bash
# The README's screenshots of the viewer: two demo runs in one folder (the
# second repeating the story, opened on sw-002), each recording shown in a
# headless Rerun viewer under Xvfb and photographed once it has loaded.
# Needs: Xvfb, a Vulkan rasterizer (Debian: xvfb mesa-vulkan-drivers), and
# rerun-sdk==0.36.3 in the Python at $PY (default: target/py/bin/python).
# Usage: docs/screenshots.sh [SECONDS]   (default 80 s a run)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-80}
py=${PY:-target/py/bin/python}
work=$(mktemp -d)
export XDG_RUNTIME_DIR=$work/xdg DISPLAY=:77
mkdir -m 700 "$XDG_RUNTIME_DIR"
Xvfb :77 -screen 0 1600x900x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $xvfb 2>/dev/null || true' EXIT
repoint=$PWD/target/release/repoint
shoot() { # recording, png
  local port=19876
  # Its own process group: pip's `rerun` is a wrapper around the real viewer.
  setsid "$(dirname "$py")/rerun" --headless --port $port --bind 127.0.0.1 --window-size 1600x900 "$1" >/dev/null 2>&1 &
  local viewer=$!
  sleep 25 # loading and laying out a 100 MB recording on a software rasterizer
  "$py" -c "from rerun.experimental import ViewerClient as V; V.connect('rerun+http://127.0.0.1:$port/proxy').save_screenshot('$2')"
  sleep 3
  kill -- -$viewer 2>/dev/null || true
}
(cd "$work" && "$repoint" demo --duration "$seconds" 2> run1.log)
shoot "$work/repoint-demo.rrd" "$PWD/docs/viewer-fleet.png"
(cd "$work" && "$repoint" demo --duration "$seconds" --rerun-focus site-1/sw-002/2 2> run2.log)
shoot "$work/repoint-demo.rrd" "$PWD/docs/viewer-switch.png"
sed 's/\x1b\[[0-9;]*m//g' "$work/run2.log" > docs/demo-second-run.log
echo "wrote docs/viewer-fleet.png, docs/viewer-switch.png, docs/demo-second-run.log"
