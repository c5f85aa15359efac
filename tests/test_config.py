"""Configuration: defaults valid, TOML round trip, bad values refused with the key named."""


import pytest
from conftest import collect

from rig.config import Config, config_from_dict, config_from_toml, load_config
from rig.errors import InputError


def test_defaults_are_the_papers_protocol():
    c = Config().validate()
    assert (c.protocol.attempts, c.protocol.upright, c.candidates.n_candidates, c.protocol.pool_size) == \
        (75, 25, 500, 250)
    assert c.protocol.success_threshold == 0.8
    assert c.protocol.pregrasp_offset_m == pytest.approx(0.10)
    assert 20 <= c.gripper.force_n <= 235


def test_toml_round_trip():
    c = Config().replace(gripper={"force_n": 60.0}, camera={"noise": False})
    assert config_from_toml(c.to_toml()) == c


def test_a_first_release_key_reads_as_its_successor():
    # 0.1.0 campaigns wrote candidates.support_walls; their config.toml must still read (check, report, export)
    assert config_from_dict({"candidates": {"support_walls": True}}).candidates.hidden_sides == "walls"
    assert config_from_dict({"candidates": {"support_walls": False}}).candidates.hidden_sides == "none"
    for bad in ({"support_walls": "yes"}, {"support_walls": True, "hidden_sides": "prior"}):
        with pytest.raises(InputError, match="support_walls"):
            config_from_dict({"candidates": bad})


@pytest.mark.parametrize("data, needle", [
    ({"gripper": {"force_n": 500}}, "gripper.force_n"),
    ({"gripper": {"speed_mm_s": 0}}, "gripper.speed_mm_s"),
    ({"gripper": {"colour": 1}}, "gripper.colour"),
    ({"bogus": {}}, "[bogus]"),
    ({"camera": {"fx_px": -3.0}}, "camera.fx_px"),
    ({"camera": {"width_px": 0}}, "camera.width_px"),
    ({"camera": {"cx_px": 900.0}}, "camera.cx_px"),
    ({"camera": {"noise": "yes"}}, "camera.noise"),
    ({"protocol": {"attempts": 10, "upright": 11}}, "protocol.upright"),
    ({"protocol": {"pool_size": 300}}, "protocol.pool_size"),
    ({"physics": {"cone": "round"}}, "physics.cone"),
    ({"cloud": {"crop_x_m": [0.1]}}, "cloud.crop_x_m"),
])
def test_bad_values_are_refused_by_name(data, needle):
    with pytest.raises(InputError, match=None) as e:
        config_from_dict(data)
    assert needle in str(e.value)


def test_bad_config_file_exits_2_with_one_error_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[gripper]\nforce_n = 500\n")
    r = collect("trial", "--object", "salt", "--config", p, cwd=tmp_path)
    assert r.returncode == 2
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error:") and "gripper.force_n" in last
    assert "Traceback" not in r.stderr


def test_unreadable_and_invalid_toml(tmp_path):
    with pytest.raises(InputError):
        load_config(tmp_path / "missing.toml")
    p = tmp_path / "x.toml"
    p.write_text("[gripper\nforce_n = ")
    with pytest.raises(InputError):
        load_config(p)
