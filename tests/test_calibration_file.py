"""A calibration file read back: truncated, flipped, empty or binary, it is one line naming
the file and what is wrong."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from robotkit.calibration import CalibrationError, CalibrationRecord


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    path = tmp_path / "calibration-pendulum.json"
    CalibrationRecord.default("pendulum").replace(servo_trim=0.1).save(path)
    return path


def test_a_saved_record_reads_back(saved: Path) -> None:
    assert CalibrationRecord.load(saved).values["servo_trim"] == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda text: text[: len(text) // 2], "cut short: not valid JSON"),
        (lambda text: "", "is empty"),
        (lambda text: text.replace("0.1", "0.7", 1), "checksum does not match the values"),
        (lambda text: "[1, 2]\n", "is damaged: holds list, not a JSON object"),
    ],
    ids=["truncated", "empty", "flipped", "not-an-object"],
)
def test_a_damaged_calibration_file_is_one_line_naming_it(
    saved: Path, damage: Callable[[str], str], message: str
) -> None:
    saved.write_text(damage(saved.read_text()))
    with pytest.raises(CalibrationError) as raised:
        CalibrationRecord.load(saved)
    text = str(raised.value)
    assert str(saved) in text and message in text
    assert "\n" not in text


def test_binary_bytes_and_a_missing_file_are_named(saved: Path, tmp_path: Path) -> None:
    saved.write_bytes(b"\xff\xfe\x00 not text")
    with pytest.raises(CalibrationError, match="is damaged: not UTF-8 text"):
        CalibrationRecord.load(saved)
    with pytest.raises(CalibrationError, match=r"absent\.json is missing"):
        CalibrationRecord.load(tmp_path / "absent.json")
