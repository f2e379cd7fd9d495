"""The one TOML reader and unknown-key check (``cimodel._toml``)."""

from __future__ import annotations

import re

import pytest

from cimodel._toml import check_keys, read_toml
from cimodel.errors import ConfigError


def test_read_toml_returns_the_top_level_table(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('name = "x"\n[materials.bone]\nresistivity = 6.41\n', encoding="utf-8")
    assert read_toml(p, name="path") == {"name": "x", "materials": {"bone": {"resistivity": 6.41}}}
    assert read_toml(str(p), name="path") == read_toml(p, name="path")  # a str path works too


def test_read_toml_names_the_parameter_and_the_file(tmp_path):
    missing = tmp_path / "none.toml"
    with pytest.raises(ConfigError, match=re.escape(f"--config: config file not found: {str(missing)!r}")):
        read_toml(missing, name="--config", what="config file")
    with pytest.raises(ConfigError, match="design: TOML file not found"):
        read_toml(tmp_path, name="design")  # a folder is not a file
    bad = tmp_path / "bad.toml"
    bad.write_text("length_mm = = 3\n")
    with pytest.raises(ConfigError, match=r"path: could not read the TOML file '.*bad\.toml': "
                                          r"it is not valid TOML \(.*line 1"):
        read_toml(bad, name="path")
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "Müller"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match="path: could not read the TOML file .*utf-8"):
        read_toml(latin, name="path")


def test_check_keys_lists_the_unknown_sorted_and_the_valid_in_order():
    check_keys({"b": 1, "a": 2}, ("a", "b", "c"), where="t")  # known keys pass
    check_keys({}, (), where="t")
    with pytest.raises(ConfigError) as info:
        check_keys({"zz": 1, "a": 2, "yy": 3}, ("c", "a", "b"), where="user.toml: materials")
    assert str(info.value) == (
        "user.toml: materials: unknown keys ['yy', 'zz']; valid keys are ['c', 'a', 'b']"
    )
    with pytest.raises(ConfigError, match=re.escape("unknown keys ['x']; valid keys are []")):
        check_keys({"x": 1}, iter(()), where="t")
