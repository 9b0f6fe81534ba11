"""Scenarios from Python: load, read fields, edit them, errors that name the field."""

import pytest

import koala
from conftest import TINY


def test_builtins_load_and_round_trip_through_toml():
    assert "ci-small" in koala.builtins()
    s = koala.Scenario("ci-small")
    assert s.name == "ci-small"
    again = koala.Scenario.from_toml(s.to_toml())
    assert again == s


def test_fields_read_and_edit():
    s = koala.Scenario(TINY)
    assert s.seed == 7
    assert s.get("evaluation.frame_stride") == [12]
    edited = s.with_field("camera.timing.exposure_s", 0.002)
    assert edited.get("camera.timing.exposure_s") == 0.002
    assert s.get("camera.timing.exposure_s") != 0.002, "with_field must not change the original"
    assert edited != s
    # The mapping group `map` is driven in two cells.
    assert [r["name"] for r in s.runs()] == ["map-0", "map-1", "eval"]
    assert {r["kind"] for r in s.runs()} == {"mapping", "evaluation"}


def test_bad_input_names_the_field_or_file():
    s = koala.Scenario(TINY)
    with pytest.raises(koala.KoalaError, match="camera.nope"):
        s.with_field("camera.nope", 1)
    with pytest.raises(koala.KoalaError, match="exposure_s"):
        s.with_field("camera.timing.exposure_s", -1.0)
    with pytest.raises(koala.KoalaError, match="no such field"):
        s.get("nothing.here")
    with pytest.raises(koala.KoalaError, match="no-such-scenario"):
        koala.Scenario("no-such-scenario")
    with pytest.raises(koala.KoalaError, match="<string>"):
        koala.Scenario.from_toml("name = 3")
    with pytest.raises(koala.KoalaError, match="no run `nope`"):
        s.frames("nope")
