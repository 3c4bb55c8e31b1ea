"""Property-based fuzzing of the parsers that had none: Pozyx replies and requests, the
replay CSV reader on mutated files, the configuration loader (every section's parser, as
`nwps check-config` runs them) on mutated TOML. Whatever the input: no exception escapes but
the one documented (None / ConfigError / UsageError), and an error names what is wrong.
"""

from __future__ import annotations

import copy
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.check_config import problems_in
from companion.config import DEFAULT_CONFIG, dump_toml, load_config
from companion.replay import read_log
from companion.usage import UsageError
from sensors import pozyx
from sim import estimator_data

FIXTURE_OK = settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

# --- Pozyx --------------------------------------------------------------------------------

HEXISH = st.binary(max_size=40) | st.text("0123456789abcdefDRF,\r\n xz", max_size=40).map(
    str.encode
)


@given(line=HEXISH, length=st.integers(0, 16))
def test_pozyx_reply_is_its_exact_length_or_none(line, length):
    data = pozyx.decode_reply(line, length)
    assert data is None or (len(data) == length and line.startswith(b"D,"))


@given(line=HEXISH)
def test_pozyx_request_decodes_or_is_none(line):
    request = pozyx.decode_request(line)
    assert request is None or request.kind in ("R", "F")


@given(data=st.binary(min_size=12, max_size=12), rng=st.binary(min_size=10, max_size=10))
def test_pozyx_register_layouts_round_trip(data, rng):
    assert pozyx.encode_position(pozyx.decode_position(data)) == data
    assert pozyx.encode_device_range(pozyx.decode_device_range(rng)) == rng


class ScriptedLine:
    """A serial port whose replies are a fixed list of lines (then silence: a timeout)."""

    def __init__(self, lines: list[bytes]):
        self.lines = list(lines)

    def reset_input_buffer(self) -> None:
        pass

    def write(self, data: bytes) -> None:
        pass

    def readline(self) -> bytes:
        return self.lines.pop(0) if self.lines else b""


REPLY = st.sampled_from([b"D,01\r\n", b"D,43\r\n", b"D,00\r\n", b"D,02\r\n", b"D,\r\n"]) | (
    st.binary(min_size=12, max_size=12).map(pozyx.encode_reply)
)


@given(lines=st.lists(REPLY | HEXISH, max_size=12))
def test_pozyx_client_on_any_replies_returns_a_reading_or_counts_a_fault(lines):
    client = pozyx.PozyxClient(ScriptedLine(lines), max_polls=3)
    position = client.position_mm()
    assert position is None or (len(position) == 3 and all(isinstance(v, int) for v in position))
    if position is None:  # every failure is counted under one of the documented reasons
        assert sum(client.errors.values()) >= 1
        assert set(client.errors) <= {"timeout", "malformed", "device", "not_ready"}
    client.stream = ScriptedLine(lines)
    distance = client.range_to(0x6001)
    assert distance is None or 0 <= distance.distance_mm < 2**32


# --- the replay CSV reader ----------------------------------------------------------------

RECORDING = estimator_data.approach(load_config(), 0.5, seed=3)


def _recording_text(tmp_path) -> str:
    path = tmp_path / "rec.csv"
    RECORDING.write_csv(path)
    return path.read_text()


MUTATION = st.tuples(
    st.sampled_from(["replace", "insert", "delete", "truncate"]),
    st.floats(0, 1),
    st.text(',\n\r"x.-e9 0', max_size=6) | st.sampled_from(["nan", "inf", "1e999", "\x00", "é"]),
)


@FIXTURE_OK
@given(mutations=st.lists(MUTATION, min_size=1, max_size=4))
def test_replay_reader_on_mutated_files_parses_or_names_the_row(tmp_path, mutations):
    text = _recording_text(tmp_path)
    for action, where, piece in mutations:
        at = int(where * len(text))
        if action == "replace":
            text = text[:at] + piece + text[at + len(piece) :]
        elif action == "insert":
            text = text[:at] + piece + text[at:]
        elif action == "delete":
            text = text[:at] + text[at + 5 :]
        else:
            text = text[:at]
    path = tmp_path / "mutated.csv"
    path.write_text(text, encoding="utf-8")
    try:
        log = read_log(str(path))
    except UsageError as e:
        message = str(e)
        assert len(message.splitlines()) == 1
        named = ("row ", "missing column", "empty file", "cannot read")
        assert any(n in message for n in named), message
    else:
        assert len(log.t) == len(log.lidar_m) == len(log.uwb_ned) == len(log.attitude)


# --- the configuration loader -------------------------------------------------------------

BASE = tomllib.loads(DEFAULT_CONFIG.read_text())


def _paths(node, prefix=()) -> list[tuple]:
    """Every key path of a TOML document (tables, arrays of tables by index)."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        path = (*prefix, key)
        out.append(path)
        if isinstance(value, dict) or (
            isinstance(value, list) and value and isinstance(value[0], dict)
        ):
            out += _paths(value, path)
    return out


PATHS = [p for p in _paths(BASE) if not isinstance(p[-1], int)]
VALUES = st.sampled_from(
    [-1, 0, 1e9, -1e9, 0.5, "x", "", True, [], [1, 2], ["a"], {"k": 1}, 2**40, "/dev/null"]
)


def _child(node, key):
    """node[key] when the key fits the node (a present key of a table, an index of a list)."""
    if isinstance(node, dict) and isinstance(key, str):
        return node.get(key)
    if isinstance(node, list) and isinstance(key, int) and key < len(node):
        return node[key]
    return None


@FIXTURE_OK
@given(
    edits=st.lists(
        st.tuples(st.sampled_from(PATHS), st.sampled_from(["set", "delete", "unknown"]), VALUES),
        min_size=1,
        max_size=3,
    )
)
def test_config_loader_on_mutated_toml_names_a_key(tmp_path, edits):
    data = copy.deepcopy(BASE)
    named: set[str] = set()
    for path, action, value in edits:
        parent = data
        for key in path[:-1]:  # an earlier edit may have replaced or removed this subtree
            parent = _child(parent, key)
            if parent is None:
                break
        if not isinstance(parent, dict):
            continue
        named.update(str(k) for k in path if not isinstance(k, int))
        if action == "set":
            parent[path[-1]] = value
        elif action == "delete":
            parent.pop(path[-1], None)
        else:
            parent[f"{path[-1]}_typo"] = value
            named.add(f"{path[-1]}_typo")
    file = tmp_path / "mutated.toml"
    file.write_text(dump_toml(data))
    config, problems = problems_in(str(file))  # anything but ConfigError would escape here
    for line in problems:
        assert line.startswith(str(file)) and "Traceback" not in line
    if problems:  # at least one problem names a key (or table) that was edited
        assert any(name in line for line in problems for name in named), (edits, problems)


@FIXTURE_OK
@given(where=st.floats(0, 1), junk=st.text(max_size=8))
def test_config_loader_on_corrupted_text_is_one_config_error(tmp_path, where, junk):
    text = DEFAULT_CONFIG.read_text()
    at = int(where * len(text))
    file = tmp_path / "corrupt.toml"
    file.write_text(text[:at] + junk + text[at:], encoding="utf-8")
    config, problems = problems_in(str(file))
    assert (config is None) <= bool(problems)  # no config only with a problem to say why
    assert all(line.startswith(str(file)) for line in problems)
