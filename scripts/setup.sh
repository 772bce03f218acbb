#!/usr/bin/env bash
# Set up everything anaglyph-caustics needs on a fresh Debian machine, idempotently.
#
#   scripts/setup.sh          the package and its Python dependencies in .venv
#   scripts/setup.sh --app    also the browser app's web server (the [app] extra)
#   scripts/setup.sh --test   also the dev extra (test tools, Mitsuba, Dask, the browser
#                             app, the pinned linters) and the system packages the tests use:
#                             libllvm19 (Mitsuba 3's LLVM back end, for the cross-check),
#                             chromium (renders report.html in the report test and drives
#                             the browser app in tests/test_app.py, via Playwright), admesh
#                             and prusa-slicer (read the lens's STL/3MF back as a shop does)
#
# Fails loudly: any step that cannot be done stops the script with a non-zero exit.
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
want_app=0
for arg in "$@"; do
    [[ $arg == "--test" ]] && want_test=1
    [[ $arg == "--app" ]] && want_app=1
done

PYTHON="${PYTHON:-python3}"
if ! "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else 1)'; then
    echo "setup: Python >= 3.10 is needed (found $("$PYTHON" --version 2>&1)); set PYTHON=..." >&2
    exit 1
fi

if [[ $want_test == 1 ]]; then
    need=()
    [[ -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so || -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so.1 ]] || need+=(libllvm19)
    command -v chromium >/dev/null 2>&1 || need+=(chromium)
    command -v admesh >/dev/null 2>&1 || need+=(admesh)
    command -v prusa-slicer >/dev/null 2>&1 || need+=(prusa-slicer)
    if (( ${#need[@]} )); then
        echo "setup: installing Debian packages: ${need[*]}"
        SUDO=""
        [[ $(id -u) == 0 ]] || SUDO="sudo"
        $SUDO apt-get update -q
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${need[@]}"
    fi
    # Debian ships the library as libLLVM-19.so.1 only in some releases; Mitsuba wants a path.
    if [[ ! -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so && -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so.1 ]]; then
        ln -s libLLVM-19.so.1 /usr/lib/x86_64-linux-gnu/libLLVM-19.so
    fi
fi

if [[ ! -x .venv/bin/python ]]; then
    echo "setup: creating .venv"
    "$PYTHON" -m venv .venv
fi
extras="."
[[ $want_app == 1 ]] && extras=".[app]"
[[ $want_test == 1 ]] && extras=".[dev]"
stamp=".venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)-$want_test"
[[ $want_app == 1 ]] && stamp="$stamp-app"
if [[ ! -e "$stamp" ]]; then
    echo "setup: installing anaglyph-caustics and its dependencies into .venv (a few minutes the first time)"
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e "$extras"
    touch "$stamp"
fi
