"""The webcam letter twin's pieces that need no database (colorglove.apps.fingerspell.webcam_bench)."""

from __future__ import annotations


def test_the_letter_table_says_when_a_calibration_refused():
    from colorglove.apps.fingerspell.build import WORDS
    from colorglove.apps.fingerspell.webcam_bench import WEBCAM_WORDS, markdown

    row = {"synthetic": {"letter_accuracy": 0.5}, "masks": {"letter_accuracy": 0.9},
           "video": {"error": "no pixels of blue", "letter_accuracy": None}}
    text = markdown({"conditions": {"matrix": row, "warm": {**row, "video": {"letter_accuracy": 0.85}}}})
    assert "| matrix | 0.500 | 0.900 | refused | n/a |" in text
    assert "| warm | 0.500 | 0.900 | 0.850 | -0.050 |" in text
    assert not set(WEBCAM_WORDS) & set(WORDS)  # held out from the words the letter exemplars come from
