"""The autopilot parameter files in sitl_configs/ and their parser (companion.param_files).

Every file parses, every name is one the project knows for its autopilot (the lists in
sitl_configs/known_params/, checked against the autopilot sources named in their headers),
every parameter carries a comment saying why, and the values the companion depends on are
the ones it needs. Malformed lines are rejected with one line naming file:line.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config
from companion.param_files import (
    PX4_TYPES,
    ParamFileError,
    ardupilot_other_name,
    load_param_file,
    parse_name_list,
    parse_parm,
    parse_qgc_params,
)
from companion.settings import LinkSettings
from sim.firmware.params import load_params
from sim.mocks.parameters import DEFAULT_PARAMS as MOCK_PX4_PARAMS

CONFIGS = Path(__file__).resolve().parent.parent / "sitl_configs"
KNOWN = {".params": "px4.txt", ".parm": "ardupilot.txt"}
PARAM_FILES = sorted(p for p in CONFIGS.iterdir() if p.suffix in KNOWN)


def known(suffix: str):
    path = CONFIGS / "known_params" / KNOWN[suffix]
    return parse_name_list(path.read_text(), str(path))


def values(path: Path) -> dict[str, float]:
    return {p.name: p.value for p in load_param_file(path)}


def test_there_is_a_file_per_autopilot():
    assert {p.suffix for p in PARAM_FILES} == {".params", ".parm"}


@pytest.mark.parametrize("path", PARAM_FILES, ids=lambda p: p.name)
def test_every_parameter_is_known_commented_and_numeric(path):
    params = load_param_file(path)
    names = known(path.suffix)
    assert params
    unknown = [p.name for p in params if p.name not in names.names]
    assert not unknown, f"{path.name}: not in known_params/{KNOWN[path.suffix]}: {unknown}"
    uncommented = [p.name for p in params if not p.comment]
    assert not uncommented, f"{path.name}: no comment says why: {uncommented}"


@pytest.mark.parametrize("suffix", sorted(KNOWN))
def test_known_lists_say_which_version_they_were_checked_against(suffix):
    names = known(suffix)
    assert re.search(r"(PX4 v1\.1[4-9])|(ArduCopter 4\.\d)", names.header), names.header
    assert len(names.names) >= 20


def test_px4_file_declares_each_type_as_px4_does():
    """PX4 refuses a PARAM_SET whose type differs from its own declaration."""
    types = known(".params").types
    for p in load_param_file(CONFIGS / "px4_nwps.params"):
        assert p.mav_type == PX4_TYPES[types[p.name]], p.name
        assert (p.sysid, p.compid) == (1, 1), p.name


def test_px4_values_the_companion_depends_on():
    v = values(CONFIGS / "px4_nwps.params")
    assert v["EKF2_GPS_CTRL"] == 0
    assert int(v["EKF2_EV_CTRL"]) & 0b0001  # horizontal position from vision
    assert not int(v["EKF2_EV_CTRL"]) & 0b1000  # not our echoed yaw
    assert not int(v["COM_RC_OVERRIDE"]) & 0b10  # sticks do not end OFFBOARD
    assert 0 < v["EKF2_EV_DELAY"] <= 300
    # the four thrusters on Actuator Set px4_first_actuator..+3 (function 301 = set 1)
    first = load_config().thruster_output.px4_first_actuator
    functions = sorted(v[f"PWM_AUX_FUNC{i}"] for i in range(1, 5))
    assert functions == [300 + first + k for k in range(4)]
    # bidirectional ESCs: stopped (neutral) while disarmed and in failsafe
    for i in range(1, 5):
        neutral = (v[f"PWM_AUX_MIN{i}"] + v[f"PWM_AUX_MAX{i}"]) / 2
        assert v[f"PWM_AUX_DIS{i}"] == v[f"PWM_AUX_FAIL{i}"] == neutral


def test_the_mock_px4_uses_real_px4_names_and_types():
    types = known(".params").types
    for name, value in MOCK_PX4_PARAMS.items():
        assert name in types, f"mock PX4 parameter {name} is not a known PX4 name"
        assert types[name] == ("INT32" if isinstance(value, int) else "FLOAT"), name


def test_companion_link_baud_matches_both_autopilots():
    """The companion's default URL (serial://PORT:BAUD) and the autopilots' TELEM 2 agree;
    ArduPilot writes 921600 baud as 921."""
    baud = int(LinkSettings().url.rsplit(":", 1)[1])
    assert values(CONFIGS / "px4_nwps.params")["SER_TEL2_BAUD"] == baud
    assert values(CONFIGS / "ardupilot_nwps.parm")["SERIAL2_BAUD"] == baud // 1000


def test_collision_prevention_distance_clears_the_tool():
    """PX4 and ArduPilot measure from the sensors (at x = 0 on the paper's vehicle)."""
    tool = load_config().vehicle.tool_tip_m[0]
    assert values(CONFIGS / "px4_nwps.params")["CP_DIST"] > tool
    assert values(CONFIGS / "ardupilot_nwps.parm")["AVOID_MARGIN"] > tool


def test_ardupilot_values_the_companion_depends_on():
    v = values(CONFIGS / "ardupilot_nwps.parm")
    assert v["EK3_SRC1_POSXY"] == 6 and v["VISO_TYPE"] != 0 and v["GPS1_TYPE"] == 0
    assert int(v["GUID_OPTIONS"]) & 8  # SET_ATTITUDE_TARGET thrust is thrust, not climb rate
    # the thruster script (sitl_configs/scripts/nwps_thrusters.lua) drives Script 1-4
    assert v["SCR_ENABLE"] == 1
    assert [v[f"SERVO{n}_FUNCTION"] for n in range(9, 13)] == [94, 95, 96, 97]
    assert all(v[f"SERVO{n}_TRIM"] == 1500 for n in range(9, 13))


# --- the parser -----------------------------------------------------------------------

GOOD_PARAMS = "# header\n\n# why\n1\t1\tEKF2_EV_CTRL\t1\t6\n1\t1\tEKF2_EVP_NOISE\t0.1\t9\n"


def test_qgc_params_fields_and_comments():
    a, b = parse_qgc_params(GOOD_PARAMS, "x.params")
    assert (a.name, a.value, a.mav_type, a.line, a.comment) == ("EKF2_EV_CTRL", 1, 6, 4, "why")
    assert (b.name, b.value, b.mav_type, b.comment) == ("EKF2_EVP_NOISE", 0.1, 9, "why")


def test_a_comment_covers_its_paragraph_only():
    text = "# one\nA 1\nB 2\n# two\nC 3\n\nD 4\n"
    comments = [p.comment for p in parse_parm(text)]
    assert comments == ["one", "one", "two", ""]


def test_parm_separators_and_trailing_comments():
    params = parse_parm("A_B 1.5  # why\nC,2\nD\t-3\n", "x.parm")
    assert [(p.name, p.value) for p in params] == [("A_B", 1.5), ("C", 2.0), ("D", -3.0)]


@pytest.mark.parametrize(
    "text, expected",
    [
        ("1\t1\tEKF2_EV_CTRL\t1\n", "x.params:1: expected 5 tab-separated fields"),
        ("1 1 EKF2_EV_CTRL 1 6\n", "x.params:1: expected 5 tab-separated fields"),
        ("#\n1\t1\tEKF2_EV_CTRL\tone\t6\n", "x.params:2: EKF2_EV_CTRL: 'one' is not a number"),
        ("1\t1\tEKF2_EV_CTRL\t1.5\t6\n", "x.params:1: EKF2_EV_CTRL: '1.5' is not a valid INT32"),
        ("1\t1\tEKF2_EV_CTRL\t300\t1\n", "'300' is not a valid UINT8"),
        ("1\t1\tEKF2_EV_CTRL\t1\t11\n", "x.params:1: type: expected an integer in 1..10"),
        ("0\t1\tEKF2_EV_CTRL\t1\t6\n", "x.params:1: sysid: expected an integer in 1..255"),
        ("1\t1\tekf2_ev_ctrl\t1\t6\n", "x.params:1: 'ekf2_ev_ctrl' is not a parameter name"),
        ("1\t1\tEKF2_EVP_NOISE\tnan\t9\n", "EKF2_EVP_NOISE: 'nan' is not a finite number"),
        (
            "1\t1\tCP_DIST\t1\t9\n\n1\t1\tCP_DIST\t2\t9\n",
            "x.params:3: CP_DIST is set twice (first on line 1)",
        ),
    ],
)
def test_malformed_qgc_lines_name_file_and_line(text, expected):
    with pytest.raises(ParamFileError) as err:
        parse_qgc_params(text, "x.params")
    assert expected in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("VISO_TYPE\n", "x.parm:1: expected 'NAME value'"),
        ("VISO_TYPE 1 2\n", "x.parm:1: expected 'NAME value'"),
        ("VISO_TYPE,1,2\n", "x.parm:1: expected 'NAME value'"),
        ("# ok\nVISO_TYPE one\n", "x.parm:2: VISO_TYPE: 'one' is not a number"),
        ("VISO_TYPE inf\n", "VISO_TYPE: 'inf' is not a finite number"),
        ("1VISO 1\n", "x.parm:1: '1VISO' is not a parameter name"),
        ("SERVO10_FUNCTION_XYZ 1\n", "is not a parameter name"),  # 20 characters
        ("A 1\nA 1\n", "x.parm:2: A is set twice (first on line 1)"),
    ],
)
def test_malformed_parm_lines_name_file_and_line(text, expected):
    with pytest.raises(ParamFileError) as err:
        parse_parm(text, "x.parm")
    assert expected in str(err.value)
    assert "\n" not in str(err.value)


def test_name_list_header_types_and_errors():
    names = parse_name_list("# checked against X 1.0\n\nA INT32\nB  # why\n", "k.txt")
    assert names.header == "checked against X 1.0"
    assert names.types == {"A": "INT32", "B": None}
    with pytest.raises(ParamFileError, match=r"k\.txt:2: expected 'NAME \[INT32\|FLOAT\]'"):
        parse_name_list("A\nB DOUBLE\n", "k.txt")
    with pytest.raises(ParamFileError, match=r"k\.txt:2: A is listed twice"):
        parse_name_list("A\nA\n", "k.txt")


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(ParamFileError, match="unknown parameter file type"):
        load_param_file(tmp_path / "x.txt")
    with pytest.raises(ParamFileError, match="cannot read"):
        load_param_file(tmp_path / "missing.parm")


NAMES = st.from_regex(r"[A-Z][A-Z0-9_]{0,15}", fullmatch=True)
FLOATS = st.floats(allow_nan=False, allow_infinity=False, width=32)


@given(st.dictionaries(NAMES, FLOATS, min_size=1, max_size=8))
def test_written_parm_files_read_back(params):
    """Whatever a ground station writes as NAME value lines reads back to the same values."""
    text = "".join(f"# why {name}\n{name} {value!r}\n" for name, value in params.items())
    parsed = parse_parm(text)
    assert {p.name: p.value for p in parsed} == params
    assert all(p.comment == f"why {p.name}" for p in parsed)


@given(
    st.dictionaries(
        NAMES,
        st.one_of(
            st.tuples(st.integers(-(2**31), 2**31 - 1), st.just(6)), st.tuples(FLOATS, st.just(9))
        ),
        min_size=1,
        max_size=8,
    )
)
def test_written_qgc_files_read_back(params):
    text = "".join(f"1\t1\t{n}\t{v!r}\t{t}\n" for n, (v, t) in params.items())
    parsed = parse_qgc_params(text)
    assert {p.name: (p.value, p.mav_type) for p in parsed} == params


@given(st.text(alphabet=st.sampled_from("AB1 \t,#.-e\n"), max_size=60))
def test_any_input_parses_or_fails_with_one_line(text):
    for parse in (parse_parm, parse_qgc_params):
        try:
            parse(text, "f")
        except ParamFileError as e:
            assert re.fullmatch(r"f:\d+: [^\n]+", str(e)), str(e)


def test_ardupilot_names_of_both_generations():
    """4.7 renamed SYSID_MYGCS to MAV_GCS_SYSID and the SRn_ stream rates to MAVn_ (checked
    on the 4.7.0-dev SITL: tests/test_ardupilot_sitl.py); other MAVn_ names are not rates."""
    assert ardupilot_other_name("SYSID_MYGCS") == "MAV_GCS_SYSID"
    assert ardupilot_other_name("MAV_GCS_SYSID") == "SYSID_MYGCS"
    assert ardupilot_other_name("SR2_EXTRA1") == "MAV2_EXTRA1"
    assert ardupilot_other_name("MAV1_RAW_SENS") == "SR1_RAW_SENS"
    assert ardupilot_other_name("MAV2_OPTIONS") is None
    assert ardupilot_other_name("VISO_TYPE") is None


class FakeGcs:
    """A ground station over a dict of parameters (name -> value, MAV_PARAM_TYPE)."""

    def __init__(self, have):
        self.have = dict(have)

    def fetch_params(self):
        return dict(self.have)

    def set_param(self, name, value, mav_type):
        self.have[name] = (value, mav_type)
        return value


def test_a_46_parm_file_loads_on_47_under_the_new_names():
    gcs = FakeGcs({"MAV_GCS_SYSID": (255.0, 4), "MAV2_EXTRA1": (4.0, 4), "VISO_TYPE": (0.0, 1)})
    old = parse_parm("SYSID_MYGCS 250\nSR2_EXTRA1 10\nVISO_TYPE 1\nNOT_A_PARAM 1\n")
    report = load_params(gcs, old, autopilot="ardupilot", source="old.parm")
    assert report.renamed == {"SYSID_MYGCS": "MAV_GCS_SYSID", "SR2_EXTRA1": "MAV2_EXTRA1"}
    assert gcs.have["MAV_GCS_SYSID"] == (250.0, 4) and gcs.have["MAV2_EXTRA1"] == (10.0, 4)
    assert report.unknown == ["NOT_A_PARAM"] and "NOT_A_PARAM" in report.problems()
    px4 = load_params(FakeGcs({"MAV_GCS_SYSID": (255.0, 4)}), old[:1], autopilot="px4", source="x")
    assert px4.unknown == ["SYSID_MYGCS"]  # no renaming outside ArduPilot
