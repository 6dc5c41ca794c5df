"""Parameter files: the appendix set, validation errors that name file, key and value."""

from __future__ import annotations

import pytest

from jaxvib.params import ParameterError, parse_assignments, read_user_file


def test_reference_set_has_every_parameter_with_unit_and_source(model):
    ref = model.reference_parameters()
    assert len(ref.values) == 88
    assert ref["K_t"] == 2.4e5 and ref["m_t"] == 95.8 and ref["zeta_fp"] == 2.26
    for spec in ref.specs.values():
        assert spec.unit and spec.source and spec.kind in ("mass", "inertia", "stiffness", "length")
    assert "docs/model.md" in ref.specs["zeta_dv"].source  # an assumption, and says so
    assert "docs/model.md" in ref.specs["b_rpL"].source


def _write_full(tmp_path, model, **changes):
    ref = model.reference_parameters()
    lines = []
    for name, value in ref.values.items():
        value = changes.pop(name, value)
        lines.append(f"{name} = {value}" if not isinstance(value, str) else f"{name} = {value}")
    lines += [f"{k} = {v}" for k, v in changes.items()]
    path = tmp_path / "mine.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_user_file_round_trip(tmp_path, model):
    path = _write_full(tmp_path, model, K_SF=6e4)
    pset = read_user_file(path, model.reference_parameters())
    assert pset["K_SF"] == 6e4 and pset["m_Tg"] == 4023.0


@pytest.mark.parametrize(
    "changes, fragment",
    [
        ({"K_SFF": 1.0}, "unknown parameter 'K_SFF'; did you mean K_SF"),
        ({"m_dv": -5.0}, "[m_dv] m_dv is a mass and must be > 0 kg; got -5.0"),
        ({"I_XTg": 0.0}, "[I_XTg] I_XTg is an inertia and must be > 0"),
        ({"K_t": '"stiff"'}, "[K_t] value must be a number; got 'stiff'"),
        ({"zeta_fp": -1.0}, "[zeta_fp] zeta_fp is a distance and must be >= 0 m"),
        ({"m_dv": 1e-300}, "[m_dv] m_dv is a mass and must lie in [0.001, 1e+09] kg; got 1e-300"),
        ({"m_dv": 1e300}, "[m_dv] m_dv is a mass and must lie in [0.001, 1e+09] kg; got 1e+300"),
        ({"K_t": 1e300}, "[K_t] K_t is a stiffness and must lie in [0.001, 1e+12] N/m"),
        (
            {"m_dv": '{ value = 1000.0, kind = "stiffness" }'},
            "[m_dv] kind must be 'mass' (the model's); got 'stiffness'",
        ),
    ],
)
def test_bad_user_file_names_file_key_and_value(tmp_path, model, changes, fragment):
    path = _write_full(tmp_path, model, **changes)
    with pytest.raises(ParameterError) as err:
        read_user_file(path, model.reference_parameters())
    assert str(path) in str(err.value)
    assert fragment in str(err.value)


def test_missing_parameter_is_named(tmp_path, model):
    path = tmp_path / "short.toml"
    path.write_text("K_t = 2.4e5\n")
    with pytest.raises(ParameterError, match=r"short.toml: missing 87 parameter\(s\): m_Tg"):
        read_user_file(path, model.reference_parameters())


def test_wrong_unit_and_bad_toml(tmp_path, model):
    path = _write_full(tmp_path, model)
    path.write_text(path.read_text() + '\n[K_SF]\nvalue = 5.0\nunit = "kN/m"\n')
    with pytest.raises(ParameterError):  # duplicate key -> not valid TOML, named as such
        read_user_file(path, model.reference_parameters())
    other = tmp_path / "unit.toml"
    text = _write_full(tmp_path, model).read_text().replace("K_SF = 50000.0\n", "")
    other.write_text(text + '[K_SF]\nvalue = 50.0\nunit = "kN/m"\n')
    with pytest.raises(ParameterError, match=r"\[K_SF\] unit must be 'N/m'"):
        read_user_file(other, model.reference_parameters())
    with pytest.raises(ParameterError, match="parameter file not found"):
        read_user_file(tmp_path / "nope.toml", model.reference_parameters())


def test_a_binary_file_is_named(tmp_path, model):
    path = tmp_path / "image.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xa1\x00")
    with pytest.raises(ParameterError, match=r"image.png: not a text file \(byte 0x89 at offset 0"):
        read_user_file(path, model.reference_parameters())
    with pytest.raises(ParameterError, match=rf"{tmp_path.name}: cannot read the parameter file"):
        read_user_file(tmp_path, model.reference_parameters())


def test_overrides(model):
    ref = model.reference_parameters()
    assert parse_assignments(["K_SF=6e4"]) == {"K_SF": 6e4}
    with pytest.raises(ParameterError, match="expected NAME=VALUE"):
        parse_assignments(["K_SF"])
    with pytest.raises(ParameterError, match=r"\[K_SF\] value must be a number; got 'abc'"):
        parse_assignments(["K_SF=abc"])
    changed = ref.replace({"K_SF": 6e4})
    assert changed["K_SF"] == 6e4 and ref["K_SF"] == 5e4 and "K_SF" in changed.overrides
    with pytest.raises(ParameterError, match=r"--set: \[m_t\] m_t is a mass and must be > 0"):
        ref.replace({"m_t": -1.0}, where="--set")
    with pytest.raises(ParameterError, match=r"--set: \[m_t\] m_t is a mass and must lie in"):
        ref.replace({"m_t": 1e-300}, where="--set")
