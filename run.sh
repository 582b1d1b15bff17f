#!/usr/bin/env bash
# The user's entry point. Installs what is missing (Debian packages), then runs:
#   ./run.sh              reproduce the paper's Table 2 on the corridor scene
#   ./run.sh test         run the test suite
#   ./run.sh --help       list every subcommand
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
PY=/usr/bin/python3   # Debian's Python: the one YADE was built against
DEB_PACKAGES="yade python3-numpy python3-scipy python3-pandas python3-matplotlib python3-pytest python3-pytest-xdist python3-distributed python3-cryptography python3-shapely python3-ezdxf python3-numba python3-networkx flake8"

have_all() {
  [ -x "$PY" ] || return 1
  PYTHONPATH="$here" EVAC_NEED_YADE="$need_yade" "$PY" -s - <<'PYEOF' >/dev/null 2>&1
import os
import shutil
from importlib.util import find_spec   # found, not imported: importing them all costs ~2.5 s a command
for name in ("numpy", "scipy", "pandas", "matplotlib", "pytest", "tomllib", "distributed", "cryptography",
             "shapely", "ezdxf", "numba", "networkx", "xdist"):
    assert find_spec(name) is not None, name
assert shutil.which("flake8")
from evac.engine import yadeenv
if os.environ["EVAC_NEED_YADE"] == "1":
    yadeenv.module_dir("double")
PYEOF
}

# ./run.sh test -m "not yade" (the inner loop) runs without YADE installed
need_yade=1
if [ "${1:-}" = "test" ] && [[ " $* " == *"not yade"* ]]; then need_yade=0; fi

install_missing() {
  echo "run.sh: installing from Debian's packages: $DEB_PACKAGES" >&2
  if [ "$(id -u)" -eq 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >&2
    apt-get install -y -qq --no-install-recommends $DEB_PACKAGES >&2
  elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    sudo apt-get update -qq >&2
    sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $DEB_PACKAGES >&2
  else
    echo "run.sh: missing packages. Install them once with:" >&2
    echo "  sudo apt-get update && sudo apt-get install -y $DEB_PACKAGES" >&2
    exit 3
  fi
}

# Ctrl-C while the packages are checked: one line, exit 130 (the trap runs once the check returns)
trap 'echo "interrupted: nothing was run" >&2; exit 130' INT
if ! have_all; then
  install_missing
  if ! have_all; then
    echo "run.sh: YADE or the Python packages are still missing after the install; see the messages above." >&2
    PYTHONPATH="$here" "$PY" -s -c "from evac.engine import yadeenv; yadeenv.module_dir('double')" >&2 || true
    exit 3
  fi
fi

# Debian's packages first: a pip-installed numpy in /usr/local must not shadow the one YADE uses.
export PYTHONPATH="$here:/usr/lib/python3/dist-packages"
export PYTHONNOUSERSITE=1
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export MPLBACKEND=Agg
cd "$here"
trap - INT
if [ "${1:-}" = "test" ]; then
  shift
  # --- browser tests (tests marked browser: headless Chromium through Selenium) ---------
  # Installed when asked for: ./run.sh test --all, or -m with an expression naming browser.
  BROWSER_PACKAGES="chromium chromium-driver python3-selenium"
  want_browser=0 prev=""
  for a in "$@"; do
    case "$a" in --all) want_browser=1 ;; esac
    if [ "$prev" = "-m" ]; then case "$a" in *"not browser"*) ;; *browser*) want_browser=1 ;; esac; fi
    prev="$a"
  done
  if [ "$want_browser" = 1 ] && ! { command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1 \
       && "$PY" -s -c "import selenium" >/dev/null 2>&1; }; then
    ( DEB_PACKAGES="$BROWSER_PACKAGES"; install_missing ) || \
      echo "run.sh: could not install $BROWSER_PACKAGES; the browser tests skip (fail when CI=true)" >&2
  fi
  # --- end of the browser tests' block ---------------------------------------------------
  # Test tiers (README "Tests"): the default suite is every test not marked slow, on all cores
  # (pytest-xdist); --all adds the slow ones; -m EXPR picks tests (and leaves the slow ones out
  # unless EXPR names slow or --all is given); every other argument goes to pytest as it is.
  all=0; expr=""; args=()
  while [ $# -gt 0 ]; do
    case "$1" in
      --all) all=1 ;;
      -m) [ $# -ge 2 ] || { echo "run.sh test: -m needs an expression" >&2; exit 2; }
          expr="$2"; shift ;;
      -m*) expr="${1#-m}" ;;
      *) args+=("$1") ;;
    esac
    shift
  done
  if [ -n "$expr" ] && { [ "$all" = 1 ] || [[ "$expr" == *slow* ]]; }; then sel=(-m "$expr")
  elif [ -n "$expr" ]; then sel=(-m "($expr) and not slow")
  elif [ "$all" = 1 ]; then sel=()
  else sel=(-m "not slow"); fi
  par=()   # in parallel unless asked otherwise (-n N, -p no:xdist) or xdist is missing
  if [[ " ${args[*]-} " != *" -n"* && " ${args[*]-} " != *"no:xdist"* ]] && "$PY" -s -c "import importlib.util as u, sys; sys.exit(u.find_spec('xdist') is None)" 2>/dev/null; then
    par=(-n "${EVAC_TEST_WORKERS:-auto}")
  fi
  exec "$PY" -s -m pytest -q "${sel[@]}" "${par[@]}" -p no:cacheprovider "${args[@]}"
fi
# Python starts with Ctrl-C ignored, until evac/__main__.py sets its handler (its first lines):
# a Ctrl-C in between would print a traceback of Python's start-up
trap '' INT
exec "$PY" -s -m evac "$@"
