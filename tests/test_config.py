"""The configuration loader: the default file is valid, and every bad input names its key."""

import tomllib

import pytest

from companion.check_config import main as check_config
from companion.config import DEFAULT_CONFIG, dump_toml, load_config, parse_config
from sensors.config import ConfigError


def _default() -> dict:
    return tomllib.loads(DEFAULT_CONFIG.read_text())


def test_default_config_is_the_papers_vehicle():
    config = load_config()
    assert config.vehicle.mass_kg == pytest.approx(4.5)
    positions = [m.position_m for m in config.lidars]
    assert positions == [(0, 0.2, 0), (0, -0.2, 0), (0, 0.2, -0.15), (0, -0.2, -0.15)]
    assert all(m.direction == (1.0, 0.0, 0.0) for m in config.lidars)
    assert config.vehicle.tool_tip_m == (0.8, 0.0, 0.0)
    assert len(config.uwb.anchors) == 5


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (
            lambda d: d["vehicle"].update(mass_kg=-1),
            "[vehicle].mass_kg: expected a finite number > 0",
        ),
        (lambda d: d["vehicle"].pop("mass_kg"), "[vehicle].mass_kg: missing"),
        (lambda d: d["vehicle"].update(mass_kg="heavy"), "[vehicle].mass_kg"),
        (lambda d: d["lidars"][1].update(direction=[0, 0, 0]), "[lidars[1]].direction"),
        (
            lambda d: d["lidars"][2].update(positon_m=[0, 0, 0]),
            "[lidars[2]].positon_m: unknown key",
        ),
        (lambda d: d["lidars"][0].update(model="tfmini-x"), "[lidars[0]].model: expected one of"),
        (lambda d: d.update(lidars=d["lidars"][:2]), "lidars: expected at least 3 entries"),
        (
            lambda d: d["uwb"]["anchors"][1].update(id=0x6001),
            "[uwb].anchors: anchor ids must be unique",
        ),
        (lambda d: d.update(surprise={}), "[surprise]: unknown section"),
        (lambda d: d["vehicle"]["thrusters"][0].update(max_reverse_n=0), "max_reverse_n"),
    ],
)
def test_bad_configuration_names_the_key(mutate, expected):
    data = _default()
    mutate(data)
    with pytest.raises(ConfigError) as err:
        parse_config(data, "bad.toml")
    assert expected in str(err.value)
    assert all(line.startswith("bad.toml: ") for line in str(err.value).splitlines())


def test_every_problem_is_reported_at_once():
    data = _default()
    data["vehicle"]["mass_kg"] = 0
    data["uwb"].pop("port")
    data["lidars"][3]["baudrate"] = "fast"
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert len(err.value.problems) == 3


def test_unreadable_files_give_one_line(tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text("[vehicle\nmass_kg = 4")
    for path, message in [(tmp_path / "absent.toml", "file not found"), (broken, "not valid TOML")]:
        with pytest.raises(ConfigError, match=message):
            load_config(path)


def test_check_config_command(tmp_path, capsys):
    assert check_config([]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT_CONFIG.read_text().replace("mass_kg = 4.5", "mass_kg = -4.5"))
    assert check_config([str(bad)]) == 1
    assert "[vehicle].mass_kg" in capsys.readouterr().out


def test_written_toml_reads_back_identical():
    data = _default()
    data["lidars"][0]["port"] = '/dev/pts/7 "quoted"'
    assert tomllib.loads(dump_toml(data)) == data


def test_check_config_reports_problems_of_every_section_at_once(tmp_path, capsys):
    text = DEFAULT_CONFIG.read_text()
    for old, new in [
        ('fusion = "kalman"', 'fusion = "magic"'),
        ("horizon_stages = 25", "horizon_stages = 0"),
        ("mode_channel = 5", "mode_channel = 25"),
        ("heartbeat_timeout_s = 3.0", "heartbeat_timeout_s = -3.0"),
    ]:
        assert old in text, old
        text = text.replace(old, new)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    assert check_config([str(bad)]) == 1
    out = capsys.readouterr().out
    for key in (
        "[estimator].fusion",
        "[mpc].horizon_stages",
        "[modes.rc].mode_channel",
        "[link].heartbeat_timeout_s",
    ):
        assert key in out, key


def test_check_config_reports_the_core_sections_and_the_later_ones_in_one_pass(tmp_path, capsys):
    text = DEFAULT_CONFIG.read_text()
    for old, new in [
        ("mass_kg = 4.5", "mass_kg = -4.5"),  # [vehicle], the core schema
        ("clearance_m = 0.15", "clearance_m = -0.15"),  # [mpc] (the modes' rule waits for it)
        ("heartbeat_timeout_s = 3.0", "heartbeat_timeout_s = -3.0"),  # [link]
        ('backend = "px4_actuator"', 'backend = "ardupilot_lua"'),  # across [link]
    ]:
        assert old in text, old
        text = text.replace(old, new)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    assert check_config([str(bad)]) == 1
    out = capsys.readouterr().out.splitlines()
    for key in (
        "[vehicle].mass_kg",
        "[mpc].clearance_m",
        "[link].heartbeat_timeout_s",
        "[thruster_output].backend",
    ):
        assert sum(key in line for line in out) == 1, (key, out)
    assert out[-1] == "4 problem(s)"


def test_a_rule_across_sections_waits_for_valid_keys():
    data = _default()
    data["thruster_output"]["backend"] = "ardupilot_lua"
    data["link"]["autopilot"] = "apm"  # its own problem; the backend is not judged against it
    data["modes"]["hold_max_m"] = 0.5  # under the closest hold: tool reach + clearance + margin
    with pytest.raises(ConfigError) as err:
        parse_config(data, "bad.toml")
    assert len(err.value.problems) == 2, err.value.problems
    assert err.value.problems[0].startswith("[link].autopilot: expected one of")
    rule = err.value.problems[1]
    assert rule.startswith("[modes].hold_max_m: must be >= 1.000 m")
    assert "[vehicle].tool_tip_m" in rule and "[mpc].clearance_m" in rule
    data["mpc"]["clearance_m"] = -1  # the rule reads it: only [mpc]'s own problem
    with pytest.raises(ConfigError) as err:
        parse_config(data, "bad.toml")
    keys = [p.split(":")[0] for p in err.value.problems]
    assert keys == ["[mpc].clearance_m", "[link].autopilot"]
