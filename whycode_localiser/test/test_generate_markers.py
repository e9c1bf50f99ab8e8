"""The marker generator: files, physical size, pattern facts, detector round trip."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from whycode_localiser import generate_markers as gm
from whycode_localiser import marker_format as mf
from whycode_localiser.detector import DetectorConfig, MarkerDetector
from whycode_localiser.geometry import CameraModel


def _pixel(img: np.ndarray, centre: float, r_units: float, deg: float, s: float) -> int:
    # Angle counter-clockwise on the printed face; image y points down.
    x = centre + r_units * s * math.cos(math.radians(deg))
    y = centre - r_units * s * math.sin(math.radians(deg))
    return int(img[round(y), round(x)])


def test_cli_writes_svg_png_pdf_and_corner_sheet(tmp_path: Path) -> None:
    # Execute
    rc = gm.main(["--ids", "5", "--corner-sheet", "--dpi", "72", "--out", str(tmp_path)])
    # Assert
    assert rc == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(
        [f"whycode_b12_h3_id005.{e}" for e in ("svg", "png", "pdf")]
        + [f"corner_sheet.{e}" for e in ("svg", "png", "pdf")]
    )
    svg = (tmp_path / "whycode_b12_h3_id005.svg").read_text()
    assert "ID 5" in svg
    # Sheet = 9/7 × disc diameter wide (1800 units for a 1400-unit disc).
    width_mm = float(re.search(r'width="([0-9.]+)mm"', svg).group(1))  # type: ignore[union-attr]
    assert width_mm == pytest.approx(120.0 * 1800 / 1400, abs=0.01)
    assert (tmp_path / "corner_sheet.pdf").read_bytes().startswith(b"%PDF")


def test_png_has_the_requested_physical_size(tmp_path: Path) -> None:
    gm.main(
        [
            "--ids",
            "2",
            "--diameter-mm",
            "155.6",
            "--dpi",
            "100",
            "--formats",
            "png",
            "--out",
            str(tmp_path),
        ]
    )
    img = Image.open(tmp_path / "whycode_b12_h3_id002.png")
    # 155.6 mm disc → 200 mm sheet, as the format file says.
    assert img.width / 100 * 25.4 == pytest.approx(200.0, abs=0.5)


def test_printed_pattern_follows_the_format_facts() -> None:
    # Prepare: ID 1 prints code 1 = bits 0…10 zero, bit 11 one.
    size = 1800
    img = gm.sheet_array(1, 12, size)
    c, s = size / 2 - 0.5, 1.0
    # Assert: black disc, ring, white centre and paper.
    assert _pixel(img, c, 0, 0, s) == 255
    assert _pixel(img, c, 560, 100, s) == 0
    assert _pixel(img, c, 800, 100, s) == 255
    # Bit 0 (a 0) starts at +x going counter-clockwise: black half then white half.
    assert _pixel(img, c, 330, 7.5, s) == 0
    assert _pixel(img, c, 330, 22.5, s) == 255
    # Bit 11 (a 1) is the last sector before +x: white half then black half.
    assert _pixel(img, c, 330, 337.5, s) == 255
    assert _pixel(img, c, 330, 352.5, s) == 0
    # Counter-clockwise on the print is upwards from 3 o'clock: mirrored would read 7.5° low.
    assert _pixel(img, c, 330, -7.5, s) == 0  # bit 11's second half (black)


@pytest.mark.parametrize("marker_id", [1, 2, 7, 16])
def test_generated_png_decodes_to_its_id(tmp_path: Path, marker_id: int) -> None:
    # Prepare: the PNG seen frontally by an undistorted camera.
    gm.main(
        [
            "--ids",
            str(marker_id),
            "--dpi",
            "50",
            "--diameter-mm",
            "80",
            "--formats",
            "png",
            "--out",
            str(tmp_path),
        ]
    )
    img = np.asarray(Image.open(tmp_path / f"whycode_b12_h3_id{marker_id:03d}.png").convert("L"))
    h, w = img.shape
    cam = CameraModel.create([[1000, 0, w / 2], [0, 1000, h / 2], [0, 0, 1]], None, w, h)
    # Execute
    dets = MarkerDetector(DetectorConfig()).detect(img, cam, np.array([0.0, 0.0, -1.0]))
    # Assert
    assert [d.marker_id for d in dets] == [marker_id]
    # Bit 0 starts at +x of the print: image +x, i.e. yaw 0 in the marker plane.
    x_axis = dets[0].rotation[:, 0]
    assert math.degrees(math.atan2(-x_axis[1], x_axis[0])) == pytest.approx(0.0, abs=1.0)


def test_every_table_code_is_drawn_with_the_right_half_cells() -> None:
    table = mf.CodeTable()
    for code in table.codes:
        cells = gm.half_cells(code, 12)
        assert len(cells) == 24
        for k, bit in enumerate(mf.code_bits(code, 12)):
            assert cells[2 * k][2] == (bit == 1) and cells[2 * k + 1][2] == (bit == 0)


@pytest.mark.parametrize(
    "argv",
    [["--ids", "17"], ["--ids", "1", "--bits", "2"], ["--ids", "1", "--diameter-mm", "0"], []],
)
def test_bad_arguments_fail_clearly(
    tmp_path: Path, argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert gm.main([*argv, "--out", str(tmp_path)]) == 2
    assert "generate_markers:" in capsys.readouterr().err
