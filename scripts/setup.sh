#!/usr/bin/env bash
# Sets up a fresh machine for capaman-sim:
# - Debian packages for headless offscreen rendering (EGL through Mesa, OSMesa as the fallback),
#   and strace, with which a test proves that playback opens no file a log names (MuJoCo opens
#   files from C, where Python's audit hooks cannot see), installed only where missing (needs
#   root, as on the project's machines and CI);
# - for the viewer test (scripts/viewer_check.py): Debian's chromium (and npm, where missing), and
#   in .viewer/node_modules (git-ignored) the prebuilt Foxglove Studio web app of
#   @foxglove/studio-base@1.48.0 with the React 17 UMD builds it takes from the page, fetched only
#   when a version differs;
# - the package itself, editable (so that it finds models/capaman.xml in this checkout), with its
#   test dependencies, and the `capaman` command on PATH.
set -euo pipefail
cd "$(dirname "$0")/.."
debs="libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 strace chromium"
command -v npm >/dev/null 2>&1 || debs="$debs npm"
missing=""
for deb in $debs; do
  dpkg-query -W -f='${Status}' "$deb" 2>/dev/null | grep -q "install ok installed" || missing="$missing $deb"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing$missing" >&2
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null 2>&1 \
      || { echo "setup: apt-get install$missing failed" >&2; exit 1; }
  else
    echo "setup: missing Debian packages (offscreen rendering, strace, the viewer test):$missing (install them as root)" >&2
  fi
fi
python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore -e ".[test]"
# pyenv installs console scripts behind shims that must be regenerated
if command -v pyenv >/dev/null 2>&1; then pyenv rehash; fi
# the viewer test's web app, project-local: installed only when a package is missing or not the pinned version
viewer_packages="@foxglove/studio-base@1.48.0 react@17.0.2 react-dom@17.0.2"
viewer_ok=1
for spec in $viewer_packages; do
  name="${spec%@*}"; version="${spec##*@}"
  manifest=".viewer/node_modules/$name/package.json"
  [ -f "$manifest" ] && grep -q "\"version\": \"$version\"" "$manifest" || viewer_ok=0
done
if [ "$viewer_ok" = 0 ]; then
  if command -v npm >/dev/null 2>&1; then
    echo "setup: installing the viewer test's web app into .viewer ($viewer_packages)" >&2
    mkdir -p .viewer
    npm install --prefix .viewer --no-audit --no-fund --ignore-scripts --loglevel=error $viewer_packages >/dev/null \
      || { echo "setup: npm install of $viewer_packages failed" >&2; exit 1; }
  else
    echo "setup: no npm: the viewer test's web app is not installed" >&2
  fi
fi
