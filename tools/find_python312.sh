#!/usr/bin/env bash
# Print the path of a working Python 3.12 interpreter, or explain what to install and fail.
# Order: python3.12 on PATH (a pyenv shim counts only if it really runs), python3 if it is 3.12,
# then any pyenv-installed 3.12.x.
set -u
works() { "$1" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 12) else 1)' >/dev/null 2>&1; }
for cand in python3.12 python3; do
  if command -v "$cand" >/dev/null 2>&1 && works "$cand"; then command -v "$cand"; exit 0; fi
done
root="${PYENV_ROOT:-$HOME/.pyenv}"
for p in $(ls -d "$root"/versions/3.12* 2>/dev/null | sort -V -r); do
  if [ -x "$p/bin/python3.12" ] && works "$p/bin/python3.12"; then echo "$p/bin/python3.12"; exit 0; fi
done
echo "error: adbsmc_ros needs Python 3.12 (ROS 2 Jazzy's wheels are built for it)." >&2
echo "  Install it, e.g. 'sudo apt install python3.12 python3.12-venv' (Ubuntu 24.04)" >&2
echo "  or 'pyenv install 3.12', then run make again." >&2
exit 1
