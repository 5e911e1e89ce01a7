"""Model descriptions: presets, TOML round trip, validation messages, defect parsing."""
import dataclasses

import pytest

from oclwarp.errors import OptionError
from oclwarp.model import Defect, ModelError, load_model, model_to_toml, save_model


def test_presets():
    assert load_model("en50318").catenary.spans == 10
    assert load_model("seed18").catenary.spans == 18
    assert load_model("en50318", 4).catenary.spans == 4


def test_toml_round_trip(tmp_path):
    m = load_model("seed18", 12)
    m2 = dataclasses.replace(m, pantograph=dataclasses.replace(m.pantograph, head_mass_kg=8.25))
    p = tmp_path / "m.toml"
    save_model(m2, p)
    back = load_model(str(p))
    assert back == m2
    assert load_model(str(p), 3).catenary.spans == 3


def test_support_and_end_options_round_trip(tmp_path):
    m = load_model("en50318")
    c = dataclasses.replace(m.catenary, messenger_support="fixed", contact_wire_ends=("anchor", "weight"),
                            dropper=dataclasses.replace(m.catenary.dropper, slack_in_compression=False))
    m2 = dataclasses.replace(m, catenary=c, pantograph=dataclasses.replace(m.pantograph,
                                                                            frame_spring_rest="design_height"))
    p = tmp_path / "m.toml"
    save_model(m2, p)
    assert load_model(str(p)) == m2


@pytest.mark.parametrize("section,line,field", [
    ("[catenary]", 'messenger_support = "loose"', "catenary.messenger_support"),
    ("[catenary]", 'contact_wire_ends = ["weight"]', "catenary.contact_wire_ends"),
    ("[catenary]", 'messenger_ends = ["weight", "spring"]', "catenary.messenger_ends"),
    ("[catenary.dropper]", "slack_in_compression = 1", "catenary.dropper.slack_in_compression"),
    ("[pantograph]", 'frame_spring_rest = 0.0', "pantograph.frame_spring_rest"),
])
def test_bad_option_names_field_and_choices(tmp_path, section, line, field):
    lines = model_to_toml(load_model("en50318")).splitlines()
    key = line.split(" = ")[0]
    start = lines.index(section)
    i = next(i for i in range(start + 1, len(lines)) if lines[i].startswith(key + " "))
    lines[i] = line
    p = tmp_path / "bad.toml"
    p.write_text("\n".join(lines))
    with pytest.raises(ModelError) as e:
        load_model(str(p))
    assert field in str(e.value)


@pytest.mark.parametrize("line,field", [
    ("tension_N = -5.0", "catenary.contact_wire.tension_N"),
    ("spans = 0", "catenary.spans"),
    ("head_mass_kg = 1e9", "pantograph.head_mass_kg"),
])
def test_bad_value_names_field_and_range(tmp_path, line, field):
    text = model_to_toml(load_model("en50318"))
    key = line.split(" = ")[0]
    lines = text.splitlines()
    section = {"tension_N": "[catenary.contact_wire]", "spans": "[catenary]", "head_mass_kg": "[pantograph]"}[key]
    start = lines.index(section)
    for i in range(start + 1, len(lines)):
        if lines[i].startswith(key + " "):
            lines[i] = line
            break
    p = tmp_path / "bad.toml"
    p.write_text("\n".join(lines))
    with pytest.raises(ModelError) as e:
        load_model(str(p))
    assert field in str(e.value) and "allowed" in str(e.value)


def test_unknown_field_and_preset(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[catenary]\nspan_lenght_m = 50.0\n")
    with pytest.raises(ModelError, match="span_lenght_m"):
        load_model(str(p))
    with pytest.raises(OptionError, match="en50318"):
        load_model("no-such-model")


def test_defect_parse_and_check():
    d = Defect.parse("5:3:-10")
    assert (d.span, d.dropper) == (5, 3) and d.dz_m == pytest.approx(-0.010)
    c = load_model("en50318").catenary
    for bad, what in (("11:3:-10", "span"), ("5:0:-10", "dropper"), ("5:3:-500", "dz")):
        with pytest.raises(ModelError, match=what):
            Defect.parse(bad).check(c)
    with pytest.raises(ModelError, match="SPAN:DROPPER:DZ_MM"):
        Defect.parse("5-3")
