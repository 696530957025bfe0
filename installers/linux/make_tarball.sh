#!/usr/bin/env bash
# Turn a built bundle into a tarball that installs into the user's applications.
#
#   bash installers/linux/make_tarball.sh dist/ledloc-0.1.0 [OUTDIR]
#
# Writes OUTDIR/ledloc-<version>-linux-<arch>.tar.gz (OUTDIR defaults to the bundle's
# folder). It unpacks to ledloc-<version>/ with the bundle, the desktop entry, the icons
# and install.sh; the station PC runs:
#   tar xzf ledloc-<version>-linux-<arch>.tar.gz && ledloc-<version>/install.sh
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)

if [ $# -lt 1 ] || [ $# -gt 2 ]; then
  echo "usage: make_tarball.sh BUNDLE_DIR [OUTDIR]" >&2
  exit 2
fi
bundle=$(cd "$1" && pwd)
outdir=$(mkdir -p "${2:-$(dirname "$bundle")}" && cd "${2:-$(dirname "$bundle")}" && pwd)
name=$(basename "$bundle")
case "$name" in
  ledloc-[0-9]*) version=${name#ledloc-} ;;
  *) echo "make_tarball.sh: $bundle is not a bundle folder named ledloc-<version>" >&2; exit 2 ;;
esac
for exe in ledloc ledloc-gui; do
  [ -x "$bundle/$exe" ] || { echo "make_tarball.sh: $bundle/$exe is missing" >&2; exit 2; }
done

stage=$(mktemp -d "${TMPDIR:-/tmp}/ledloc-tarball.XXXXXX")
trap 'rm -rf "$stage"' EXIT
top="$stage/$name"
cp -a "$bundle" "$top"
install -m 0755 "$here/install.sh" "$top/install.sh"
install -D -m 0644 "$here/ledloc.desktop" "$top/share/applications/ledloc.desktop"
install -D -m 0644 "$root/resources/ledloc.png" "$top/share/icons/hicolor/256x256/apps/ledloc.png"
install -D -m 0644 "$root/resources/ledloc.svg" "$top/share/icons/hicolor/scalable/apps/ledloc.svg"
printf '%s\n' "$version" > "$top/VERSION"

tarball="$outdir/$name-linux-$(uname -m).tar.gz"
tar -C "$stage" --owner=0 --group=0 -czf "$tarball.part" "$name"
mv "$tarball.part" "$tarball"
echo "== $(basename "$tarball"): $(du -h "$tarball" | cut -f1) in $outdir"
