#!/usr/bin/env bash
# Creates (or refreshes) the project's own virtual environment in .venv, installs everything phongval needs,
# then runs the given command inside it:   bash tools/env.sh COMMAND [ARGS...]
# - Debian's libllvm19 is installed when running as root with apt-get available: drjit's fast llvm variants need it
#   (with the system's LLVM 14/15 drjit aborts the process). Elsewhere phongval falls back to scalar_rgb with a warning.
# - Packages come from pyproject.toml (ranges) constrained by constraints.txt (every package pinned exactly); the
#   venv is re-created from scratch when either file changes (their hash is stored in .venv/.phongval-stamp), and
#   the set-up fails if the installed set differs from constraints.txt (a dependency left unpinned, say).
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

stamp=$(cat "$root/pyproject.toml" "$root/constraints.txt" | sha256sum | cut -c1-16)
if [[ ! -x "$venv/bin/python" || "$(cat "$venv/.phongval-stamp" 2>/dev/null)" != "$stamp" ]]; then
  echo "phongval setup: creating $venv" >&2
  "$py" -m venv --clear "$venv"
  pins=("-c" "$root/constraints.txt")
  "$venv/bin/python" -m pip install -q "${pins[@]}" --upgrade pip setuptools wheel >&2
  # --build-constraint pins the isolated build of phongval itself (setuptools, wheel) as well
  "$venv/bin/python" -m pip install -q "${pins[@]}" --build-constraint "$root/constraints.txt" -e "$root[test,bench,docs]" >&2
  # the installed set must be exactly the pinned one: anything missing from constraints.txt was resolved freely
  "$venv/bin/python" - "$root/constraints.txt" >&2 <<'PY'
import subprocess, sys
def norm(lines):
    return {ln.strip().lower().replace("_", "-") for ln in lines if ln.strip() and not ln.lstrip().startswith("#")}
want = norm(open(sys.argv[1]).read().splitlines())
have = norm(subprocess.run([sys.executable, "-m", "pip", "freeze", "--all", "--exclude-editable"], check=True,
                           capture_output=True, text=True).stdout.splitlines())
if want != have:
    sys.exit("phongval setup: .venv differs from constraints.txt; installed but not pinned: "
             f"{sorted(have - want) or 'none'}; pinned but not installed: {sorted(want - have) or 'none'}")
PY
  echo "$stamp" > "$venv/.phongval-stamp"
fi
cd "$root"
export PATH="$venv/bin:$PATH"
exec "$@"
