#!/usr/bin/env bash
# Creates (or refreshes) the project's own virtual environment in .venv, installs everything phongval needs,
# then runs the given command inside it:   bash tools/env.sh COMMAND [ARGS...]
# - Debian's libllvm19 is installed when running as root with apt-get available: drjit's fast llvm variants need it
#   (with the system's LLVM 14/15 drjit aborts the process). Elsewhere phongval falls back to scalar_rgb with a warning.
# - The venv is rebuilt only when pyproject.toml changes (its hash is stored in .venv/.phongval-stamp).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="$root/.venv"
py=${PHONGVAL_PYTHON:-python3.11}
command -v "$py" >/dev/null 2>&1 || py=python3

if ! ls /usr/lib/x86_64-linux-gnu/libLLVM.so.19* >/dev/null 2>&1 && ! ls /usr/lib/*/libLLVM-19.so* >/dev/null 2>&1; then
  if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null 2>&1; then
    echo "phongval setup: installing libllvm19 (for Mitsuba's llvm variants)" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19) >&2 \
      || echo "phongval setup: WARNING: libllvm19 could not be installed; Mitsuba will fall back to scalar_rgb" >&2
  else
    echo "phongval setup: WARNING: libllvm19 missing and not root; Mitsuba will fall back to scalar_rgb" >&2
  fi
fi

# Debian's Chromium, for the headless browser check of the HTML reports (tests/test_browser.py)
if ! command -v chromium >/dev/null 2>&1; then
  if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null 2>&1; then
    echo "phongval setup: installing chromium (browser check of the reports)" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >&2 \
      || echo "phongval setup: WARNING: chromium could not be installed; the browser test will fail" >&2
  fi
fi

stamp=$(sha256sum "$root/pyproject.toml" | cut -c1-16)
if [[ ! -x "$venv/bin/python" || "$(cat "$venv/.phongval-stamp" 2>/dev/null)" != "$stamp" ]]; then
  echo "phongval setup: creating $venv" >&2
  "$py" -m venv "$venv"
  "$venv/bin/python" -m pip install -q --upgrade pip >&2
  "$venv/bin/python" -m pip install -q -e "$root[test,bench]" >&2
  echo "$stamp" > "$venv/.phongval-stamp"
fi
cd "$root"
export PATH="$venv/bin:$PATH"
exec "$@"
