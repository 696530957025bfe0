#!/usr/bin/env bash
# The system packages GenICam cameras (the ledloc[genicam] extra) need, on Debian/Ubuntu:
# Aravis with its introspection data, the fake GigE Vision camera the tests run against,
# and what pip needs to build PyGObject and pycairo (compiler, headers, pkg-config).
# Installs only what is missing, so it is quick on a machine that has them.
set -euo pipefail
pkgs=(gir1.2-aravis-0.8 aravis-tools libgirepository1.0-dev libcairo2-dev pkg-config gcc)
# PyGObject builds against the Python that runs pip; a system Python needs its headers
if ! python3 -c 'import os, sys, sysconfig; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))'; then
  pkgs+=(python3-dev)
fi
bash "$(dirname "$0")/apt-missing.sh" "GenICam cameras" "${pkgs[@]}"
