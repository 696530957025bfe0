"""Render resources/ledloc.svg to resources/ledloc.png (256x256) and resources/ledloc.ico.

    QT_QPA_PLATFORM=offscreen python installers/make_icons.py [--out DIR]

Needs PySide6 (QtSvg), which the project installs. The .ico holds 16, 24, 32, 48, 64 and
128 px images as 32-bit bitmaps and the 256 px image as PNG, the layout Windows expects
for application and installer icons. Run it again after changing the SVG; the outputs are
committed beside it.
"""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SVG = ROOT / "resources" / "ledloc.svg"
ICO_SIZES = (16, 24, 32, 48, 64, 128, 256)


def render(svg: Path, size: int):
    """The SVG drawn on a transparent size x size QImage (ARGB32, premultiplied)."""
    from PySide6 import QtCore, QtGui, QtSvg

    renderer = QtSvg.QSvgRenderer(str(svg))
    if not renderer.isValid():
        raise SystemExit(f"make_icons: {svg} is not a valid SVG")
    image = QtGui.QImage(size, size, QtGui.QImage.Format.Format_ARGB32_Premultiplied)
    image.fill(QtCore.Qt.GlobalColor.transparent)
    painter = QtGui.QPainter(image)
    painter.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing)
    renderer.render(painter, QtCore.QRectF(0, 0, size, size))
    painter.end()
    return image


def png_bytes(image) -> bytes:
    from PySide6 import QtCore

    buf = QtCore.QBuffer()
    buf.open(QtCore.QIODevice.OpenModeFlag.WriteOnly)
    if not image.save(buf, "PNG"):
        raise SystemExit("make_icons: could not encode a PNG")
    return bytes(buf.data())


def dib_bytes(image) -> bytes:
    """An icon bitmap: BITMAPINFOHEADER, 32-bit BGRA rows bottom-up, then the 1-bit AND mask."""
    from PySide6 import QtGui

    size = image.width()
    img = image.convertToFormat(QtGui.QImage.Format.Format_ARGB32)  # straight alpha, BGRA in memory
    header = struct.pack("<IiiHHIIiiII", 40, size, 2 * size, 1, 32, 0, 0, 0, 0, 0, 0)
    rows = []
    for y in range(size - 1, -1, -1):
        line = img.constScanLine(y)
        rows.append(bytes(line)[:4 * size])
    mask_stride = ((size + 31) // 32) * 4
    mask = bytes(mask_stride * size)  # all 0: the alpha channel decides
    return header + b"".join(rows) + mask


def ico_bytes(images: dict[int, bytes]) -> bytes:
    """The ICO container: ICONDIR, one ICONDIRENTRY per image, then the images."""
    count = len(images)
    out = [struct.pack("<HHH", 0, 1, count)]
    offset = 6 + 16 * count
    blobs = []
    for size, blob in sorted(images.items()):
        dim = 0 if size >= 256 else size
        out.append(struct.pack("<BBBBHHII", dim, dim, 0, 0, 1, 32, len(blob), offset))
        offset += len(blob)
        blobs.append(blob)
    return b"".join(out + blobs)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Render the ledloc icons from resources/ledloc.svg.")
    p.add_argument("--svg", type=Path, default=SVG)
    p.add_argument("--out", type=Path, default=ROOT / "resources", help="folder for ledloc.png and ledloc.ico")
    args = p.parse_args(argv)

    from PySide6 import QtGui

    app = QtGui.QGuiApplication.instance() or QtGui.QGuiApplication(sys.argv[:1])  # noqa: F841
    args.out.mkdir(parents=True, exist_ok=True)
    images = {size: render(args.svg, size) for size in ICO_SIZES}
    (args.out / "ledloc.png").write_bytes(png_bytes(images[256]))
    ico = {size: png_bytes(img) if size >= 256 else dib_bytes(img) for size, img in images.items()}
    (args.out / "ledloc.ico").write_bytes(ico_bytes(ico))
    print(f"wrote {args.out / 'ledloc.png'} and {args.out / 'ledloc.ico'} ({', '.join(map(str, ICO_SIZES))} px)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
