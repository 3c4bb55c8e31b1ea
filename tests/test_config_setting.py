"""The generic reader of declared settings: one field per key, Section's messages."""

import math
from dataclasses import dataclass

import pytest

from sensors.config import DEGREES, MILLISECONDS, Section, declared, read_settings, setting


@dataclass(frozen=True)
class Example:
    rate_hz: float = setting(50.0, unit="Hz", positive=True)
    cycles: int = setting(3, min=1)
    mode: str = setting("a", choices=("a", "b"))
    enabled: bool = setting(True)
    normal: tuple[float, float, float] = setting((1.0, 0.0, 0.0), normalise=True)
    axes: tuple[str, ...] = setting((), choices=("roll", "pitch"))
    max_tilt_rad: float = setting(0.1, key="max_tilt_deg", conversion=DEGREES, max=30.0)
    debounce_s: float = setting(0.05, key="debounce_ms", conversion=MILLISECONDS, min=0.0)
    derived: float = 0.0  # not a key of the file


def _read(table: dict, **given) -> tuple[Example, list[str]]:
    problems: list[str] = []
    section = Section(table, "example", problems)
    value = read_settings(section, Example, **given)
    section.finish()
    return value, problems


def test_absent_keys_are_the_declared_defaults():
    assert _read({}) == (Example(), [])


def test_values_are_read_and_converted_to_si():
    table = {"normal": [0, 2, 0], "axes": ["pitch"], "max_tilt_deg": 10, "debounce_ms": 80}
    value, problems = _read(table, derived=2.0)
    assert problems == []
    assert value.normal == (0.0, 1.0, 0.0) and value.axes == ("pitch",)
    assert value.max_tilt_rad == math.radians(10) and value.debounce_s == pytest.approx(0.08)
    assert value.derived == 2.0


def test_every_problem_names_its_key_in_the_files_units():
    table = {
        "rate_hz": 0, "cycles": 0, "mode": "c", "enabled": 1, "normal": [0, 0, 0],
        "axes": ["yaw"], "max_tilt_deg": 45, "derived": 1.0,
    }  # fmt: skip
    _, problems = _read(table)
    assert problems == [
        "[example].rate_hz: expected a finite number > 0, got 0",
        "[example].cycles: expected an integer >= 1, got 0",
        "[example].mode: expected one of 'a', 'b', got 'c'",
        "[example].enabled: expected true or false, got 1",
        "[example].normal: expected a list of 3 finite numbers (non-zero), got [0, 0, 0]",
        "[example].axes: expected a list of roll, pitch, got ['yaw']",
        "[example].max_tilt_deg: expected a finite number in [-inf, 30.0], got 45",
        "[example].derived: unknown key",
    ]


def test_declared_settings_carry_the_files_key_and_default():
    by_name = {d.name: d for d in declared(Example)}
    assert "derived" not in by_name
    assert by_name["max_tilt_rad"].key == "max_tilt_deg"
    assert by_name["max_tilt_rad"].file_default == pytest.approx(math.degrees(0.1))


def test_a_bound_the_reader_would_not_check_is_refused():
    @dataclass(frozen=True)
    class Wrong:
        channel: int = setting(1, min=1, max=18)  # Section.integer checks a minimum only

    with pytest.raises(TypeError, match="Wrong.channel"):
        declared(Wrong)
