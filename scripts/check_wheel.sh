#!/usr/bin/env bash
# Builds the wheel, installs it into a fresh virtual environment (no system site-packages, no
# checkout on the path) and runs the command from an empty folder: the package must find its
# model and cases inside itself, as it does when installed from an index.
#   bash scripts/check_wheel.sh            # evaluate --case 1 and replay 1
#   bash scripts/check_wheel.sh --reproduce # and reproduce --quick (minutes)
# The dependencies' wheels are kept in $CAPAMAN_WHEELHOUSE (default ~/.cache/capaman-sim/wheels):
# `pip download` fetches only what is missing there and the venv installs from it without the
# index, so a second run takes a minute, not ten, even where pip's HTTP cache stores nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
wheelhouse=${CAPAMAN_WHEELHOUSE:-${XDG_CACHE_HOME:-$HOME/.cache}/capaman-sim/wheels}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export PIP_ROOT_USER_ACTION=ignore PIP_DISABLE_PIP_VERSION_CHECK=1
pip_quiet=(--quiet)
mkdir -p "$wheelhouse"
# built from a copy of the files git knows (tracked or new, not ignored): an in-tree build would
# leave build/ behind, whose stale modules a later build ships
mkdir "$work/src"
git ls-files -z --cached --others --exclude-standard | tar --null -T - --ignore-failed-read -cf - 2>/dev/null \
  | tar -xf - -C "$work/src"
python3 -m pip wheel "${pip_quiet[@]}" --no-deps -w "$work/dist" "$work/src"
wheel=("$work"/dist/capaman_sim-*.whl)
# every module and data file of the tree is in the wheel (the model as capaman_sim/models/)
python3 - "${wheel[0]}" "$work/src" <<'PY'
import sys, zipfile
from pathlib import Path
names = set(zipfile.ZipFile(sys.argv[1]).namelist())
src = Path(sys.argv[2])
want = {str(p.relative_to(src)) for top in ("capaman_sim", "capaman", "optimize", "validate")
        for p in (src / top).rglob("*") if p.is_file() and p.suffix in (".py", ".toml")}
want |= {f"capaman_sim/models/{p.name}" for p in (src / "models").glob("*.xml")}
missing = sorted(want - names)
if missing:
    sys.exit(f"check_wheel: the wheel leaves out {', '.join(missing)}")
PY
python3 -m pip download "${pip_quiet[@]}" -d "$wheelhouse" "${wheel[0]}"
rm -f "$wheelhouse"/capaman_sim-*.whl  # pip download keeps a copy of the wheel itself: never install a stale one
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install "${pip_quiet[@]}" --no-index --find-links "$wheelhouse" "${wheel[0]}"
mkdir "$work/empty"
cd "$work/empty"
# neither this checkout nor the editable install may be what runs
export PATH="$work/venv/bin:$PATH"
unset PYTHONPATH CAPAMAN_MODEL
where=$(python -c 'import capaman_sim, capaman_sim.model as m; print(capaman_sim.__file__, m.DEFAULT_MODEL_PATH)')
case $where in
  "$work/venv/"*" $work/venv/"*) ;;
  *) echo "check_wheel: the venv imports capaman_sim or its model from outside itself: $where" >&2; exit 1 ;;
esac
capaman evaluate --case 1
capaman replay 1
if [ "${1:-}" = --reproduce ]; then capaman reproduce --quick; fi
echo "check_wheel: the wheel runs from an empty folder" >&2
