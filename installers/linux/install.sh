#!/usr/bin/env bash
# Install ledloc for the current user (no root needed), update it, or remove it.
#
#   ./install.sh               install this version (older versions are removed)
#   ./install.sh --uninstall   remove ledloc, its commands, menu entry and icons
#
# The program goes to PREFIX/lib/ledloc-<version> (PREFIX defaults to ~/.local), the
# commands ledloc and ledloc-gui to PREFIX/bin, the menu entry and the icons to
# $XDG_DATA_HOME (default ~/.local/share), or to PREFIX/share when PREFIX is given.
# Settings and measurements are not touched by either.
set -euo pipefail
src=$(cd "$(dirname "$0")" && pwd)
version=$(cat "$src/VERSION")

if [ -n "${PREFIX:-}" ]; then
  data=$PREFIX/share
else
  PREFIX=$HOME/.local
  data=${XDG_DATA_HOME:-$HOME/.local/share}
fi
libdir=$PREFIX/lib
appdir=$libdir/ledloc-$version
bindir=$PREFIX/bin
desktop=$data/applications/ledloc.desktop
icons=$data/icons/hicolor
icon_files=("$icons/256x256/apps/ledloc.png" "$icons/scalable/apps/ledloc.svg")

refresh_menus() {
  if command -v update-desktop-database >/dev/null 2>&1; then
    update-desktop-database -q "$data/applications" 2>/dev/null || true
  fi
  if command -v gtk-update-icon-cache >/dev/null 2>&1 && [ -f "$icons/index.theme" ]; then
    gtk-update-icon-cache -q -t "$icons" 2>/dev/null || true
  fi
}

# the folders of earlier installs by this script: PREFIX/lib/ledloc-*/ with VERSION and ledloc-gui
old_installs() {
  local d
  for d in "$libdir"/ledloc-*; do
    if [ -d "$d" ] && [ -f "$d/VERSION" ] && [ -e "$d/ledloc-gui" ] && [ "$d" != "$1" ]; then
      printf '%s\n' "$d"
    fi
  done
}

remove_links() {
  local exe target
  for exe in ledloc ledloc-gui; do
    if [ -L "$bindir/$exe" ]; then
      target=$(readlink "$bindir/$exe")
      case "$target" in "$libdir"/ledloc-*) rm -f "$bindir/$exe" ;; esac
    fi
  done
}

if [ "${1:-}" = "--uninstall" ]; then
  remove_links
  rm -f "$desktop" "${icon_files[@]}"
  while IFS= read -r d; do rm -rf "$d"; done < <(old_installs "")
  refresh_menus
  echo "ledloc removed from $PREFIX"
  exit 0
elif [ $# -gt 0 ]; then
  echo "usage: install.sh [--uninstall]" >&2
  exit 2
fi

case "$appdir" in
  *[\"\`\$\\%\&\|]*) echo "install.sh: cannot install under $appdir (it has one of \" \` \$ \\ % & |)" >&2; exit 2 ;;
esac

# the program: copied beside, then moved in place, so a failed copy leaves the old one working
if [ "$src" != "$appdir" ]; then
  mkdir -p "$libdir"
  rm -rf "$appdir.new"
  cp -a "$src" "$appdir.new"
  rm -rf "$appdir"
  mv "$appdir.new" "$appdir"
fi
while IFS= read -r d; do rm -rf "$d"; done < <(old_installs "$appdir")

mkdir -p "$bindir"
for exe in ledloc ledloc-gui; do
  ln -sfn "$appdir/$exe" "$bindir/$exe"
done

# the menu entry runs this install by its full path, so it works whatever PATH is
exec_path=$appdir/ledloc-gui
case "$exec_path" in *" "*) exec_value="\"$exec_path\"" ;; *) exec_value=$exec_path ;; esac
mkdir -p "$(dirname "$desktop")"
sed -e "s|^Exec=.*|Exec=$exec_value|" -e "s|^TryExec=.*|TryExec=$exec_path|" \
  "$appdir/share/applications/ledloc.desktop" > "$desktop.part"
mv "$desktop.part" "$desktop"
install -D -m 0644 "$appdir/share/icons/hicolor/256x256/apps/ledloc.png" "${icon_files[0]}"
install -D -m 0644 "$appdir/share/icons/hicolor/scalable/apps/ledloc.svg" "${icon_files[1]}"
refresh_menus

echo "ledloc $version installed in $appdir"
echo "  menu entry: $desktop"
echo "  commands:   $bindir/ledloc-gui, $bindir/ledloc"
case ":$PATH:" in
  *":$bindir:"*) ;;
  *) echo "  note: $bindir is not on PATH; the menu entry works regardless" ;;
esac
