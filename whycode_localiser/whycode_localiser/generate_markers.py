"""Printable WhyCode-compatible markers: SVG (vector), PNG and PDF (raster at a chosen dpi).

Each marker is drawn on the original generator's 1800 × 1800 sheet (outer black disc r = 700,
cutting circle r = 899, edge ticks), scaled so the black disc has the requested physical
diameter, with a label strip below naming the ID, code, bit count and Hamming distance.
``--corner-sheet`` adds one page holding the four arena-corner markers with their corners.

    generate_markers --ids 5 6 7 --diameter-mm 120 --out markers/
    generate_markers --all --bits 12 --hamming 3 --formats svg png
    generate_markers --corner-sheet --corner-ids 1 2 3 4 --diameter-mm 100
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from whycode_localiser import marker_format as mf

SHEET = 1800.0
"""Sheet side in generator units (the outer disc radius is 700 units)."""
LABEL = 160.0
"""Height of the label strip below the sheet [units]."""
CORNER_NAMES = ("(0, 0)", "(W, 0)", "(W, H)", "(0, H)")


def units_per_mm(diameter_mm: float) -> float:
    return 2 * mf.SHEET_UNITS_OUTER_RADIUS / diameter_mm


def half_cells(code: int, bits: int) -> list[tuple[float, float, bool]]:
    """(start, end, is_white) of every half-sector, angles in degrees CCW on the printed face."""
    sector = 360.0 / bits
    out = []
    for k, bit in enumerate(mf.code_bits(code, bits)):
        a0 = k * sector
        out.append((a0, a0 + sector / 2, bit == 1))
        out.append((a0 + sector / 2, a0 + sector, bit == 0))
    return out


def label_text(marker_id: int, code: int, bits: int, hamming: int, diameter_mm: float) -> str:
    return f"ID {marker_id}  code {code} ({bits} bits, h{hamming})  Ø {diameter_mm:g} mm"


def _wedge_path(cx: float, cy: float, r: float, a0: float, a1: float) -> str:
    """SVG path of a pie wedge from angle a0 to a1 (degrees CCW on the face; SVG y is down)."""
    x0, y0 = cx + r * math.cos(math.radians(a0)), cy - r * math.sin(math.radians(a0))
    x1, y1 = cx + r * math.cos(math.radians(a1)), cy - r * math.sin(math.radians(a1))
    # CCW on the face is a negative (sweep-flag 0) arc in SVG's y-down frame.
    return f"M{cx:.3f},{cy:.3f} L{x0:.3f},{y0:.3f} A{r:.3f},{r:.3f} 0 0 0 {x1:.3f},{y1:.3f} Z"


def marker_svg_elements(code: int, bits: int, cx: float, cy: float) -> list[str]:
    """SVG elements of one marker sheet centred at (cx, cy), in generator units."""
    r_out = mf.SHEET_UNITS_OUTER_RADIUS
    el = [
        f'<circle cx="{cx}" cy="{cy}" r="{mf.CUT_RADIUS * r_out:.3f}" fill="white" '
        f'stroke="black" stroke-width="2"/>',
        f'<circle cx="{cx}" cy="{cy}" r="{r_out:.3f}" fill="black"/>',
        f'<circle cx="{cx}" cy="{cy}" r="{mf.RING_INNER_RADIUS * r_out:.3f}" fill="white"/>',
    ]
    r_code = mf.RING_INNER_RADIUS * r_out
    for a0, a1, white in half_cells(code, bits):
        if not white:
            el.append(f'<path d="{_wedge_path(cx, cy, r_code, a0, a1)}" fill="black"/>')
    el.append(f'<circle cx="{cx}" cy="{cy}" r="{mf.CODE_INNER_RADIUS * r_out:.3f}" fill="white"/>')
    h = SHEET / 2
    tick = 30.0
    for x0, y0, x1, y1 in (
        (cx, cy - h, cx, cy - h + tick),
        (cx, cy + h - tick, cx, cy + h),
        (cx - h, cy, cx - h + tick, cy),
        (cx + h - tick, cy, cx + h, cy),
    ):
        el.append(
            f'<line x1="{x0}" y1="{y0}" x2="{x1}" y2="{y1}" stroke="black" stroke-width="3"/>'
        )
    return el


def marker_svg(marker_id: int, code: int, bits: int, hamming: int, diameter_mm: float) -> str:
    """A whole SVG document: one sheet plus its label strip, at physical size."""
    upm = units_per_mm(diameter_mm)
    w, h = SHEET, SHEET + LABEL
    body = marker_svg_elements(code, bits, SHEET / 2, SHEET / 2)
    text = label_text(marker_id, code, bits, hamming, diameter_mm)
    return _svg_doc(w, h, upm, [*body, _svg_text(SHEET / 2, SHEET + 0.62 * LABEL, text)])


def _svg_text(x: float, y: float, text: str) -> str:
    return (
        f'<text x="{x}" y="{y}" font-family="DejaVu Sans, Arial, sans-serif" '
        f'font-size="{0.45 * LABEL:.1f}" text-anchor="middle">{text}</text>'
    )


def _svg_doc(w: float, h: float, upm: float, body: Sequence[str]) -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w / upm:.3f}mm" '
        f'height="{h / upm:.3f}mm" viewBox="0 0 {w} {h}">\n'
        f'<rect x="0" y="0" width="{w}" height="{h}" fill="white"/>\n'
        + "\n".join(body)
        + "\n</svg>\n"
    )


def _font(px: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    try:
        return ImageFont.truetype("DejaVuSans.ttf", px)
    except OSError:
        return ImageFont.load_default(px)


def draw_marker(
    draw: ImageDraw.ImageDraw, code: int, bits: int, cx: float, cy: float, s: float
) -> None:
    """Draw one sheet centred at (cx, cy) px with ``s`` px per generator unit."""
    r_out = mf.SHEET_UNITS_OUTER_RADIUS * s

    def disc(r: float, fill: int) -> None:
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=fill)

    rc = mf.CUT_RADIUS * r_out
    draw.ellipse(
        [cx - rc, cy - rc, cx + rc, cy + rc], fill=255, outline=0, width=max(1, round(2 * s))
    )
    disc(r_out, 0)
    r_code = mf.RING_INNER_RADIUS * r_out
    disc(r_code, 255)
    for a0, a1, white in half_cells(code, bits):
        if not white:
            # PIL angles run clockwise from +x in its y-down frame: negate ours.
            draw.pieslice([cx - r_code, cy - r_code, cx + r_code, cy + r_code], -a1, -a0, fill=0)
    disc(mf.CODE_INNER_RADIUS * r_out, 255)
    h, t = SHEET / 2 * s, 30 * s
    lw = max(1, round(3 * s))
    for x0, y0, x1, y1 in (
        (cx, cy - h, cx, cy - h + t),
        (cx, cy + h - t, cx, cy + h),
        (cx - h, cy, cx - h + t, cy),
        (cx + h - t, cy, cx + h, cy),
    ):
        draw.line([x0, y0, x1, y1], fill=0, width=lw)


def marker_image(
    marker_id: int,
    code: int,
    bits: int,
    hamming: int,
    diameter_mm: float,
    dpi: float,
    supersample: int = 3,
) -> Image.Image:
    """A mono8 image of one sheet and its label at ``dpi`` (antialiased by supersampling)."""
    px_per_unit = dpi / 25.4 / units_per_mm(diameter_mm)
    s = px_per_unit * supersample
    w, h = round(SHEET * s), round((SHEET + LABEL) * s)
    img = Image.new("L", (w, h), 255)
    draw = ImageDraw.Draw(img)
    draw_marker(draw, code, bits, SHEET / 2 * s - 0.5, SHEET / 2 * s - 0.5, s)
    text = label_text(marker_id, code, bits, hamming, diameter_mm)
    draw.text(
        (w / 2, (SHEET + 0.5 * LABEL) * s),
        text,
        fill=0,
        anchor="mm",
        font=_font(max(8, round(0.4 * LABEL * s))),
    )
    return img.resize((round(w / supersample), round(h / supersample)), Image.Resampling.BOX)


def corner_sheet_image(
    table: mf.CodeTable, corner_ids: Sequence[int], diameter_mm: float, dpi: float
) -> Image.Image:
    """One page with the four corner markers in a 2 × 2 grid, each labelled with its corner."""
    tiles = []
    for marker_id, name in zip(corner_ids, CORNER_NAMES, strict=True):
        tile = marker_image(
            marker_id, table.code_for_id(marker_id), table.bits, table.hamming, diameter_mm, dpi
        )
        draw = ImageDraw.Draw(tile)
        draw.text(
            (tile.width * 0.03, tile.width * 0.03),
            f"corner {name}",
            fill=0,
            font=_font(max(8, round(tile.width * 0.035))),
        )
        tiles.append(tile)
    tw, th = tiles[0].size
    page = Image.new("L", (2 * tw, 2 * th), 255)
    # Laid out as in the arena seen from above: (0,H) (W,H) on top, (0,0) (W,0) below.
    for tile, (col, row) in zip(tiles, [(0, 1), (1, 1), (1, 0), (0, 0)], strict=True):
        page.paste(tile, (col * tw, row * th))
    return page


def corner_sheet_svg(table: mf.CodeTable, corner_ids: Sequence[int], diameter_mm: float) -> str:
    upm = units_per_mm(diameter_mm)
    tw, th = SHEET, SHEET + LABEL
    body: list[str] = []
    for marker_id, name, (col, row) in zip(
        corner_ids, CORNER_NAMES, [(0, 1), (1, 1), (1, 0), (0, 0)], strict=True
    ):
        ox, oy = col * tw, row * th
        code = table.code_for_id(marker_id)
        body += marker_svg_elements(code, table.bits, ox + SHEET / 2, oy + SHEET / 2)
        text = label_text(marker_id, code, table.bits, table.hamming, diameter_mm)
        body.append(_svg_text(ox + SHEET / 2, oy + SHEET + 0.62 * LABEL, text))
        body.append(
            f'<text x="{ox + 60}" y="{oy + 110}" font-family="DejaVu Sans, Arial" '
            f'font-size="64">corner {name}</text>'
        )
    return _svg_doc(2 * tw, 2 * th, upm, body)


def _save(img: Image.Image, svg: str, stem: Path, formats: Sequence[str], dpi: float) -> list[Path]:
    written = []
    if "svg" in formats:
        p = stem.with_suffix(".svg")
        p.write_text(svg, encoding="utf-8")
        written.append(p)
    if "png" in formats:
        p = stem.with_suffix(".png")
        img.save(p, dpi=(dpi, dpi))
        written.append(p)
    if "pdf" in formats:
        p = stem.with_suffix(".pdf")
        img.convert("L").save(p, "PDF", resolution=dpi)
        written.append(p)
    return written


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="generate_markers", description=__doc__.split("\n\n")[0])
    sel = p.add_mutually_exclusive_group()
    sel.add_argument("--ids", type=int, nargs="+", help="marker IDs to draw")
    sel.add_argument("--all", action="store_true", help="every ID of the table")
    p.add_argument(
        "--diameter-mm",
        type=float,
        default=120.0,
        help="outer black disc diameter [mm] (default 120)",
    )
    p.add_argument("--bits", type=int, default=mf.DEFAULT_BITS, help="code bits (default 12)")
    p.add_argument(
        "--hamming",
        type=int,
        default=mf.DEFAULT_HAMMING,
        help="minimum Hamming distance of the ID table (default 3)",
    )
    p.add_argument("--dpi", type=float, default=300.0, help="raster resolution (default 300)")
    p.add_argument(
        "--formats", nargs="+", default=["svg", "png", "pdf"], choices=["svg", "png", "pdf"]
    )
    p.add_argument(
        "--corner-sheet",
        action="store_true",
        help="also write corner_sheet.* with the four corner markers",
    )
    p.add_argument(
        "--corner-ids",
        type=int,
        nargs=4,
        default=[1, 2, 3, 4],
        help="IDs at arena corners (0,0) (W,0) (W,H) (0,H) (default 1 2 3 4)",
    )
    p.add_argument("--out", type=Path, default=Path("markers"), help="output directory")
    p.add_argument("--list", action="store_true", help="print the ID table and exit")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        table = mf.CodeTable(args.bits, args.hamming)
    except ValueError as e:
        print(f"generate_markers: {e}", file=sys.stderr)
        return 2
    if args.list:
        for i, code in enumerate(table.codes, start=1):
            print(f"{i:4d}  {code:6d}  {code:0{args.bits}b}")
        return 0
    if not (5.0 <= args.diameter_mm <= 2000.0) or not (50.0 <= args.dpi <= 2400.0):
        print(
            "generate_markers: --diameter-mm must be in 5..2000 and --dpi in 50..2400",
            file=sys.stderr,
        )
        return 2
    ids = list(range(1, table.num_ids + 1)) if args.all else (args.ids or [])
    wanted = [*ids, *(args.corner_ids if args.corner_sheet else [])]
    bad = [i for i in wanted if not 1 <= i <= table.num_ids]
    if bad:
        print(
            f"generate_markers: IDs {bad} not in 1..{table.num_ids} for {args.bits} bits, "
            f"hamming {args.hamming}",
            file=sys.stderr,
        )
        return 2
    if not ids and not args.corner_sheet:
        print(
            "generate_markers: nothing to do (give --ids, --all or --corner-sheet)", file=sys.stderr
        )
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for marker_id in ids:
        code = table.code_for_id(marker_id)
        svg = marker_svg(marker_id, code, table.bits, table.hamming, args.diameter_mm)
        img = marker_image(marker_id, code, table.bits, table.hamming, args.diameter_mm, args.dpi)
        stem = args.out / f"whycode_b{table.bits}_h{table.hamming}_id{marker_id:03d}"
        written += _save(img, svg, stem, args.formats, args.dpi)
    if args.corner_sheet:
        img = corner_sheet_image(table, args.corner_ids, args.diameter_mm, args.dpi)
        svg = corner_sheet_svg(table, args.corner_ids, args.diameter_mm)
        written += _save(img, svg, args.out / "corner_sheet", args.formats, args.dpi)
    for p in written:
        print(p)
    return 0


def sheet_array(code: int, bits: int, size_px: int) -> np.ndarray:  # pragma: no cover - helper
    """The bare marker sheet as a (size, size) uint8 array (no label), for quick checks."""
    s = size_px / SHEET
    img = Image.new("L", (size_px, size_px), 255)
    draw_marker(ImageDraw.Draw(img), code, bits, size_px / 2 - 0.5, size_px / 2 - 0.5, s)
    return np.asarray(img)


if __name__ == "__main__":
    sys.exit(main())
