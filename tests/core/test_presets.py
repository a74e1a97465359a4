"""The one TOML preset loader (core/presets.py): schema checks, one error line per problem."""

import re

import pytest

from core.errors import InputError
from core.presets import (
    BOOLEAN,
    COUNT,
    NUMBER,
    POSITIVE,
    PRESETS_DIR,
    STRING,
    STRINGS,
    Table,
    load_preset,
    one_of,
    preset_error,
)

SCHEMA = Table(
    keys={
        "name": STRING,
        "k": COUNT,
        "variant": one_of("ch4", "ch5"),
        "mirror": BOOLEAN,
        "sets": STRINGS,
        "weights": Table(keys={"prior": NUMBER, "pose": POSITIVE}, required=("prior", "pose")),
        "bones": Table(values=STRING, expected="a non-empty table of bone = joint", non_empty=True),
    },
    required=("name",),
)


def _load(tmp_path, text: str, format: str | None = None) -> dict:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    return load_preset(path, SCHEMA, "test preset", format=format)


def _one_line(excinfo) -> str:
    message = str(excinfo.value)
    assert "\n" not in message
    return message


def test_a_preset_that_fits_comes_back_as_read(tmp_path):
    text = 'name = "x"\nk = 3\nvariant = "ch5"\nsets = ["a"]\n[weights]\nprior = 1\npose = 0.5\n'
    assert _load(tmp_path, text) == {
        "name": "x",
        "k": 3,
        "variant": "ch5",
        "sets": ["a"],
        "weights": {"prior": 1, "pose": 0.5},
    }
    format = 'format = "pose_from_video.test/1"\nname = "x"\n'
    assert _load(tmp_path, format, "pose_from_video.test/1") == {"name": "x"}


def test_an_unknown_key_names_the_file_the_key_and_the_known_keys(tmp_path):
    with pytest.raises(InputError) as e:
        _load(tmp_path, 'name = "x"\nspeed = 2\n')
    assert _one_line(e) == (
        "bad.toml: expected keys among ['name', 'k', 'variant', 'mirror', 'sets', 'weights', "
        "'bones'], got ['speed']"
    )
    with pytest.raises(InputError, match=re.escape("expected [weights] keys among ['prior'")):
        _load(tmp_path, 'name = "x"\n[weights]\nprior = 1\npose = 1\nsmooth = 1\n')


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("k = 0", "bad.toml: expected k an integer > 0, got 0"),
        ("k = 2.5", "bad.toml: expected k an integer > 0, got 2.5"),
        ("k = true", "bad.toml: expected k an integer > 0, got True"),
        ('variant = "ch6"', "bad.toml: expected variant ch4 or ch5, got 'ch6'"),
        ('mirror = "yes"', "bad.toml: expected mirror true or false, got 'yes'"),
        ('sets = ["a", 1]', "bad.toml: expected sets a list of strings, got ['a', 1]"),
        ("weights = 3", "bad.toml: expected weights a table, got 3"),
        (
            "[weights]\nprior = 1\npose = -1",
            "bad.toml: expected [weights] pose a number > 0, got -1",
        ),
        ("[bones]", "bad.toml: expected bones a non-empty table of bone = joint, got {}"),
        ('[bones]\n"a.L" = 1', 'bad.toml: expected [bones] "a.L" a string, got 1'),
    ],
)
def test_a_wrong_type_names_the_field_expected_and_got(tmp_path, line, message):
    with pytest.raises(InputError) as e:
        _load(tmp_path, f'name = "x"\n{line}\n')
    assert _one_line(e) == message


def test_missing_keys_are_listed(tmp_path):
    with pytest.raises(InputError) as e:
        _load(tmp_path, "k = 1\n")
    assert _one_line(e) == "bad.toml: expected keys ['name'], missing ['name']"
    with pytest.raises(InputError) as e:
        _load(tmp_path, 'name = "x"\n[weights]\npose = 1\n')
    assert _one_line(e) == "bad.toml: expected [weights] keys ['prior', 'pose'], missing ['prior']"
    required = Table(keys={"weights": SCHEMA.keys["weights"]}, required=("weights",))
    (tmp_path / "none.toml").write_text("", encoding="utf-8")
    with pytest.raises(InputError, match=re.escape("none.toml: expected [weights] keys")):
        load_preset(tmp_path / "none.toml", required)  # an absent table lacks its keys


def test_a_missing_or_broken_file_and_a_wrong_format(tmp_path):
    with pytest.raises(InputError) as e:
        load_preset(tmp_path / "missing.toml", SCHEMA, "test preset")
    assert _one_line(e) == (
        f"{tmp_path / 'missing.toml'}: expected a readable test preset TOML file, got none"
    )
    with pytest.raises(InputError, match=r"^bad.toml: expected valid TOML, got ") as e:
        _load(tmp_path, 'name = "x\n')
    _one_line(e)
    with pytest.raises(InputError) as e:
        _load(tmp_path, 'name = "x"\n', "pose_from_video.test/1")
    assert _one_line(e) == "bad.toml: expected format 'pose_from_video.test/1', got None"


def test_preset_error_words_a_check_of_a_preset_kind():
    e = preset_error(PRESETS_DIR / "rigs" / "mixamo.toml", "hips", "a bone of [bones]", "Hip")
    assert isinstance(e, InputError)
    assert str(e) == "mixamo.toml: expected hips a bone of [bones], got 'Hip'"


def test_every_shipped_preset_loads():
    from core.ingest.mocap import load_skeleton_presets
    from core.knowledge.features import load_feature_sets
    from core.retarget.rig_map import load_rig_presets
    from core.solve.config import load_image_config, load_solver_config, video_solver_presets

    assert len(load_skeleton_presets()) == len(list((PRESETS_DIR / "skeletons").glob("*.toml")))
    assert len(load_rig_presets()) == len(list((PRESETS_DIR / "rigs").glob("*.toml")))
    assert "F5" in load_feature_sets()
    assert video_solver_presets() == ["ch4", "ch5", "pfv"]
    assert [load_solver_config(n).name for n in video_solver_presets()] == ["ch4", "ch5", "pfv"]
    assert load_image_config().weights == (0.8, 1.4, 1.8)


def test_a_solver_preset_without_weights_is_refused(tmp_path):
    from core.solve.config import load_solver_config

    bad = tmp_path / "bad.toml"
    bad.write_text('variant = "ch5"\ncontrol_case = 2\n', encoding="utf-8")
    with pytest.raises(InputError) as e:
        load_solver_config(str(bad))
    assert _one_line(e) == (
        "bad.toml: expected [weights] keys ['prior', 'pose', 'control', 'smooth'], missing "
        "['prior', 'pose', 'control', 'smooth']"
    )
    bad.write_text("control_case = 3\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"^bad.toml: expected control_case 1 or 2, got 3$"):
        load_solver_config(str(bad))
