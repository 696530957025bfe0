#!/usr/bin/env bash
# The system libraries Qt (PySide6) loads, offscreen included, on Debian/Ubuntu.
# Installs only what is missing, so it is quick on a machine that has them.
set -euo pipefail
here=$(dirname "$0")
bash "$here/apt-missing.sh" "Qt" libegl1 libgl1 libopengl0 libxkbcommon0 libfontconfig1 fonts-dejavu-core \
  libglib2.0-0 libdbus-1-3 libx11-6
