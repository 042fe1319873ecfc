#!/usr/bin/env bash
# The Debian packages the report page, video and their tests need (issue 17), installed only when missing:
#   chromium                        headless browser of the report-page tests (and the README screenshot)
#   libegl1 libegl-mesa0 libgl1-mesa-dri   MuJoCo's headless EGL rendering (MUJOCO_GL=egl)
#   libosmesa6                      the OSMesa fall-back (MUJOCO_GL=osmesa)
# Root installs them (CI runs as root on a fresh machine: apt-get update first); others are told the command.
set -euo pipefail
missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }
have_lib 'libEGL.so.1 ' || missing+=(libegl1)
have_lib 'libEGL_mesa.so.0 ' || missing+=(libegl-mesa0)
[ -d /usr/lib/x86_64-linux-gnu/dri ] || [ -d /usr/lib/aarch64-linux-gnu/dri ] || missing+=(libgl1-mesa-dri)
have_lib 'libOSMesa.so' || missing+=(libosmesa6)
if [ ${#missing[@]} -eq 0 ]; then
  echo "viz-deps: chromium, EGL and OSMesa present"
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "viz-deps: missing ${missing[*]}; install with: sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
echo "viz-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq "${missing[@]}" >/dev/null
echo "viz-deps: installed ${missing[*]}"
