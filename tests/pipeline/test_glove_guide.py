"""`colorglove glove-guide`: a to-scale PDF of the one glove."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from colorglove.pipeline.stages.glove_guide import SCALE_BAR_MM, finger_boundaries, write_guide
from colorglove.runtime.errors import InputError


@pytest.fixture(scope="module")
def guide(tmp_path_factory):
    return write_guide(tmp_path_factory.mktemp("guide") / "guide.pdf", size_mm=190, hand="right", paper="a4")


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
def test_the_guide_has_palm_back_and_legend_pages_on_a4(guide):
    data = guide.read_bytes()
    assert data.startswith(b"%PDF")
    assert len(re.findall(rb"/Type\s*/Page\b", data)) == 3
    boxes = {tuple(round(float(x)) for x in m) for m in re.findall(rb"/MediaBox\s*\[\s*0 0 ([\d.]+) ([\d.]+)", data)}
    assert boxes == {(595, 842)}  # A4 in points
    assert not guide.with_name(guide.name + ".partial").exists()


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
@pytest.mark.skipif(shutil.which("pdftoppm") is None, reason="needs pdftoppm (Debian poppler-utils)")
def test_the_printed_scale_bar_measures_100_mm(guide, tmp_path):
    import cv2

    dpi = 300
    subprocess.run(["pdftoppm", "-r", str(dpi), "-f", "1", "-l", "1", "-gray", "-png", str(guide),
                    str(tmp_path / "p")], check=True)
    img = cv2.imread(str(next(tmp_path.glob("p*.png"))), cv2.IMREAD_GRAYSCALE)
    # the bar is the longest dark horizontal run on the page's lowest 40 mm
    low = img[-int(40 / 25.4 * dpi):]
    longest = max(np.count_nonzero(row < 100) for row in low)
    assert longest / dpi * 25.4 == pytest.approx(SCALE_BAR_MM, abs=0.5)


def _longest_run(dark: np.ndarray) -> int:
    """Length of the longest run of True in a 1-D boolean array."""
    edges = np.flatnonzero(np.diff(np.r_[0, dark.astype(np.int8), 0]))
    return int((edges[1::2] - edges[::2]).max()) if len(edges) else 0


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
@pytest.mark.skipif(shutil.which("pdftoppm") is None, reason="needs pdftoppm (Debian poppler-utils)")
def test_a_190_mm_hand_fits_us_letter_with_the_scale_bar_upright_beside_it(tmp_path):
    import cv2

    pdf = write_guide(tmp_path / "letter.pdf", size_mm=190, hand="right", paper="letter")
    boxes = {tuple(round(float(x)) for x in m) for m in re.findall(rb"/MediaBox\s*\[\s*0 0 ([\d.]+) ([\d.]+)",
                                                                   pdf.read_bytes())}
    assert boxes == {(612, 792)}  # US letter in points
    dpi = 300
    for page in (1, 2):  # palm and back: the thumb is on either side
        subprocess.run(["pdftoppm", "-r", str(dpi), "-f", str(page), "-l", str(page), "-gray", "-png", str(pdf),
                        str(tmp_path / f"p{page}")], check=True)
        img = cv2.imread(str(next(tmp_path.glob(f"p{page}*.png"))), cv2.IMREAD_GRAYSCALE)
        # the bar is the longest unbroken dark vertical run in the page's leftmost 30 mm (the title's
        # letters cross those columns too, above it)
        left = img[:, : int(30 / 25.4 * dpi)] < 100
        longest = max(_longest_run(col) for col in left.T)
        assert longest / dpi * 25.4 == pytest.approx(SCALE_BAR_MM, abs=0.5), page
    with pytest.raises(InputError, match="does not fit on letter at 1:1; use --paper a3"):
        write_guide(tmp_path / "big.pdf", size_mm=200, paper="letter")


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
def test_finger_seams_run_from_the_tip_in_order_between_the_creases():
    from colorglove.pipeline.stages.glove_guide import _hand

    fingers = finger_boundaries(*_hand(190.0))
    assert list(fingers) == ["thumb", "index", "middle", "ring", "little"]
    for name, rec in fingers.items():
        creases = list(rec["creases_mm"].values())
        assert creases == sorted(creases, reverse=True), name  # base joint farthest from the tip
        for side in ("palm", "back"):
            runs = rec[side]
            assert runs[0][0] <= 4.0, (name, side)  # starts at the fingertip
            assert all(a[1] == b[0] for a, b in zip(runs, runs[1:], strict=False))  # contiguous
            assert all(a[2] != b[2] for a, b in zip(runs, runs[1:], strict=False))  # each run a new patch
    # a bigger hand: every distance grows in proportion
    big = finger_boundaries(*_hand(209.0))
    assert big["index"]["creases_mm"]["PIP"] == pytest.approx(1.1 * fingers["index"]["creases_mm"]["PIP"], rel=0.03)


def test_bad_guide_options_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="--paper must be one of a4, letter, a3"):
        write_guide(tmp_path / "g.pdf", paper="a5")
    with pytest.raises(InputError, match="--hand must be right or left"):
        write_guide(tmp_path / "g.pdf", hand="both")
    with pytest.raises(InputError, match="does not fit on a4 at 1:1; use --paper a3"):
        write_guide(tmp_path / "g.pdf", size_mm=255)
