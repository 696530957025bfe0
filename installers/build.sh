#!/usr/bin/env bash
# Build the station bundle: a fresh build environment, ledloc and PyInstaller installed in
# it, the one-folder bundle dist/ledloc-<version>/ (ledloc-gui and ledloc), its smoke test,
# then (on Linux) the tarball dist/ledloc-<version>-linux-<arch>.tar.gz.
#
#   bash installers/build.sh [--reuse-venv] [--no-smoke] [--no-tarball]
#
#   --reuse-venv   keep build/installer-venv if it exists (faster; the default starts afresh)
#   --no-smoke     skip the smoke test
#   --no-tarball   skip the Linux tarball
# Environment: PYTHON (default python3, 3.11 or newer, built with a shared libpython),
#              LEDLOC_BUILD_VENV (default build/installer-venv).
set -euo pipefail
cd "$(dirname "$0")/.."

reuse=0 smoke=1 tarball=1
for arg in "$@"; do
  case "$arg" in
    --reuse-venv) reuse=1 ;;
    --no-smoke) smoke=0 ;;
    --no-tarball) tarball=0 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "build.sh: unknown option $arg (see --help)" >&2; exit 2 ;;
  esac
done

start=$(date +%s)
python=${PYTHON:-python3}
venv=${LEDLOC_BUILD_VENV:-build/installer-venv}
export PIP_DISABLE_PIP_VERSION_CHECK=1

version=$("$python" installers/bundle_config.py version)
name=$("$python" installers/bundle_config.py bundle-name)
echo "== building $name"

if [ "$reuse" -eq 0 ] || [ ! -x "$venv/bin/python" ]; then
  rm -rf "$venv"
  "$python" -m venv "$venv"
fi
# setuptools builds in build/lib: clear it, or modules deleted from the source come back
rm -rf build/lib build/bdist.*
"$venv/bin/pip" install -q "pyinstaller>=6.10,<7" .
# the checkout's current code, even when the version number has not changed
"$venv/bin/pip" install -q --no-deps --force-reinstall .
rm -rf build/lib build/bdist.*

rm -rf "dist/$name"
"$venv/bin/pyinstaller" --noconfirm --log-level WARN \
  --distpath dist --workpath build/pyinstaller installers/ledloc.spec
built=$(date +%s)

if [ "$smoke" -eq 1 ]; then
  "$python" installers/smoke_test.py "dist/$name"
fi
if [ "$tarball" -eq 1 ] && [ "$(uname -s)" = Linux ]; then
  bash installers/linux/make_tarball.sh "dist/$name"
fi

end=$(date +%s)
echo "== $name: $(du -sh "dist/$name" | cut -f1) in dist/$name ($(find "dist/$name" -type f | wc -l) files)"
echo "== build $((built - start)) s, total $((end - start)) s (version $version)"
