"""`nwps replay`: the CSV round trip and every kind of bad input."""

from __future__ import annotations

import gc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion import cli
from companion import replay as replay_module
from companion.config import load_config
from companion.replay import INPUT_COLUMNS, read_log
from companion.usage import UsageError
from sensors.estimator import Estimator
from sensors.estimator_batch import OUTPUT_COLUMNS
from sim import estimator_data

CONFIG = load_config()
HEADER = ",".join(INPUT_COLUMNS)


def replay(tmp_path, text: str, *extra: str) -> tuple[int, str]:
    src, out = tmp_path / "in.csv", tmp_path / "out.csv"
    src.write_text(text)
    return cli.main(["replay", str(src), "--out", str(out), *extra]), str(out)


def test_round_trip_equals_the_estimator_in_memory(tmp_path, capsys):
    recording = estimator_data.approach(CONFIG, 0.5, 20, seed=21)
    src = tmp_path / "in.csv"
    recording.write_csv(src)
    out = tmp_path / "out.csv"
    assert cli.main(["replay", str(src), "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == ",".join(OUTPUT_COLUMNS)
    table = np.genfromtxt(out, delimiter=",", skip_header=1)
    assert len(table) == len(recording.t)
    expected = recording.replay(Estimator(CONFIG))
    np.testing.assert_allclose(table, expected, atol=1e-6)  # the file keeps 6 decimals
    assert np.percentile(recording.wall_errors(table), 95) <= 0.03
    assert "rows/s" in capsys.readouterr().err


def test_the_estimator_leaves_no_reference_cycles():
    # nwps replay runs without the cycle collector: a cycle per row would pile up garbage.
    recording = estimator_data.faults(CONFIG, seed=23)
    gc.collect()
    gc.disable()
    try:
        estimator = Estimator(CONFIG)
        recording.replay(estimator)
        _ = estimator.wall_estimate, estimator.estimate(recording.t[-1])
        del estimator
        assert gc.collect() == 0
    finally:
        gc.enable()


def test_fusion_option(tmp_path, capsys):
    recording = estimator_data.static(CONFIG, 2.0, samples=50, seed=22)
    src = tmp_path / "in.csv"
    recording.write_csv(src)
    assert (
        cli.main(["replay", str(src), "--out", str(tmp_path / "o.csv"), "--fusion", "fuzzy"]) == 0
    )
    assert "fuzzy" in capsys.readouterr().err


def test_column_order_extra_columns_quotes_blanks_and_crlf_read_the_same(tmp_path):
    # The reader converts all cells at once: any CSV layout of the same numbers is one log.
    recording = estimator_data.static(CONFIG, 2.0, samples=30, seed=5)
    plain = tmp_path / "plain.csv"
    recording.write_csv(plain)
    rows = [line.split(",") for line in plain.read_text().splitlines()]
    variant = [["note", *reversed(rows[0])]] + [
        ['"x, y"', *(f'"{c}"' if c else " " for c in reversed(row))] for row in rows[1:]
    ]
    other = tmp_path / "variant.csv"
    other.write_text("\r\n".join(",".join(row) for row in variant) + "\r\n")
    a, b = read_log(str(plain)), read_log(str(other))
    for x, y in zip(a[:5], b[:5], strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.dropped == b.dropped
    assert a.lidar_present.sum() == 4 * recording.has_lidar.sum()


def test_the_first_bad_row_is_named(tmp_path, capsys):
    rows = [HEADER, "0.0,2,2,2,2,,,,,,", "0.01,2,2,x,2,,,,,,", "0.02,2,2"]
    code, _ = replay(tmp_path, "\n".join(rows) + "\n")
    assert code == 2
    assert "row 3, column lidar3_m: 'x' is not a number" in capsys.readouterr().err
    code, _ = replay(tmp_path, "\n".join(rows[:2] + rows[3:]) + "\n")
    assert code == 2
    assert "row 3: 3 cells, the header has 11" in capsys.readouterr().err


def test_missing_column_is_named(tmp_path, capsys):
    code, _ = replay(tmp_path, HEADER.replace(",uwb_e_m", "") + "\n")
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "missing column(s) uwb_e_m" in err and len(err.splitlines()) == 1


def test_non_numeric_cell_is_named(tmp_path, capsys):
    rows = [HEADER, "0.0,2.0,2.0,2.0,2.0,,,,,,", "0.01,2.0,two,2.0,2.0,,,,,,"]
    code, _ = replay(tmp_path, "\n".join(rows) + "\n")
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "row 3, column lidar2_m: 'two' is not a number" in err


def test_bad_ranges_are_invalid_samples_not_errors(tmp_path, capsys):
    rows = [HEADER] + [
        f"{k / 100},2.0,{bad},2.0,2.0,,,,0,0,0" for k, bad in enumerate(["nan", "inf", "-1", "0"])
    ]
    code, out = replay(tmp_path, "\n".join(rows) + "\n")
    assert code == 0
    assert "4 lidar invalid" in capsys.readouterr().err
    table = np.genfromtxt(out, delimiter=",", skip_header=1)
    assert table[-1, 1] == pytest.approx(2.0, abs=1e-6)


def test_partial_uwb_fix_and_backwards_time(tmp_path, capsys):
    code, _ = replay(tmp_path, f"{HEADER}\n0.0,,,,,-2.0,,-1.5,,,\n")
    assert code == 2 and "uwb_e_m empty" in capsys.readouterr().err
    code, _ = replay(tmp_path, f"{HEADER}\n0.1,2,2,2,2,,,,,,\n0.05,2,2,2,2,,,,,,\n")
    assert code == 2 and "row 3, column t" in capsys.readouterr().err


def test_unreadable_input(tmp_path, capsys):
    assert cli.main(["replay", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read" in capsys.readouterr().err


CELLS = st.sampled_from(["", "", "1.5", "2", "-1", "nan", "inf", "1e999", "x", " ", "0"])


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(rows=st.lists(st.lists(CELLS, min_size=10, max_size=12), max_size=6))
def test_any_cells_end_in_output_or_one_line(tmp_path, capfd, rows):
    text = HEADER + "\n" + "\n".join(f"{k * 0.01}," + ",".join(r) for k, r in enumerate(rows))
    code, _ = replay(tmp_path, text + "\n")
    err = capfd.readouterr().err.strip()
    assert code in (0, 2)
    assert len(err.splitlines()) == 1 and "Traceback" not in err


NUMBERS = ["", "", "1.5", "-2", "+.5", "1e-3", "nan", "-inf", "Infinity", "1e999", "0"]
GROUP = st.just([""] * 3) | st.lists(st.sampled_from(NUMBERS), min_size=3, max_size=3)
ROW = st.tuples(st.lists(st.sampled_from(NUMBERS), min_size=4, max_size=4), GROUP, GROUP)
NOT_PLAIN = ["x", " 1", "1_0", "nan(1)", "1e", "0x1", '"2"', "\u0661", "7,8"]  # general path


def read_both_ways(path, monkeypatch):
    """read_log's log (or its error) with the plain-file reader and with the general one."""

    def read():
        try:
            return read_log(str(path))
        except UsageError as e:
            return str(e)

    fast = read()
    with monkeypatch.context() as m:
        m.setattr(replay_module, "_plain_numbers", lambda *args: None)
        return fast, read()


def assert_same_log(fast, general):
    if isinstance(general, str):
        assert fast == general
        return
    for x, y in zip(fast[:5], general[:5], strict=True):
        np.testing.assert_array_equal(x, y)
    assert fast.dropped == general.dropped


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    rows=st.lists(ROW.map(lambda groups: sum(groups, [])), min_size=1, max_size=5),
    other=st.none() | st.tuples(st.integers(0, 49), st.sampled_from(NOT_PLAIN)),
)
def test_the_plain_file_reader_equals_the_general_one(tmp_path, monkeypatch, rows, other):
    # read_log parses plain files on their bytes in C; the general path (a Python string per
    # cell) must give the same log, or the same error, for any cells: numbers, and one cell
    # of another kind (in a LIDAR, UWB or attitude column, or in the note, which is ignored).
    cells = [[f"{k * 0.01}", *row, "7"] for k, row in enumerate(rows)]
    if other is not None:
        k, cell = other
        cells[k // 12 % len(cells)][1 + k % 11] = cell
    src = tmp_path / "in.csv"
    src.write_text(HEADER + ",note\n" + "\n".join(",".join(row) for row in cells) + "\n")
    assert_same_log(*read_both_ways(src, monkeypatch))


@pytest.mark.parametrize("cell", NOT_PLAIN)
def test_a_cell_that_is_not_plain_reads_as_in_the_general_reader(tmp_path, monkeypatch, cell):
    # Some are numbers to the general reader (" 1", '"2"', the Arabic-Indic 1), some errors.
    src = tmp_path / "in.csv"
    src.write_text(f"{HEADER}\n0.0,2,2,2,2,,,,0,0,0\n0.01,2,{cell},2,2,,,,0,0,0\n")
    assert_same_log(*read_both_ways(src, monkeypatch))
