"""Settings dataclasses as their own config schema (sportcap.config.from_mapping)."""

from __future__ import annotations

import dataclasses

import pytest

from sportcap.config import from_mapping, setting, to_mapping
from sportcap.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Inner:
    count: int = setting(3, 1, 10)


@dataclasses.dataclass(frozen=True)
class Outer:
    weight: float = setting(0.5, 0.0, 1.0)
    name: str | None = None
    mode: str = setting("fast", choices=("fast", "slow"))
    bands: tuple[float, ...] = (0.0, 7.0)
    pair: tuple[int, int] = (2, 3)
    on: bool = True
    inner: Inner = dataclasses.field(default_factory=Inner)

    def __post_init__(self):
        if self.bands != tuple(sorted(self.bands)):
            raise ValueError("bands: must increase")


def test_overrides_only_what_they_name():
    got = from_mapping(Outer, {"weight": 1, "inner": {"count": 5}, "bands": [1, 2.5]}, "f.yaml")
    assert got == Outer(weight=1.0, bands=(1.0, 2.5), inner=Inner(5))
    assert isinstance(got.weight, float) and isinstance(got.bands, tuple)
    assert from_mapping(Outer, None, "f.yaml") == Outer()
    assert from_mapping(Outer, {"name": None}, "f.yaml").name is None
    assert from_mapping(Outer, {"name": "x"}, "f.yaml").name == "x"


def test_round_trip_through_plain_data():
    cfg = Outer(weight=0.25, pair=(4, 5), inner=Inner(7))
    assert from_mapping(Outer, to_mapping(cfg), "f.yaml") == cfg


@pytest.mark.parametrize("bad, message", [
    ({"weight": 2}, "f.yaml: sec.weight: expected a number in [0, 1], got 2"),
    ({"weight": float("nan")}, "f.yaml: sec.weight: expected a number, got nan (not a finite number)"),
    ({"weight": float("inf")}, "f.yaml: sec.weight: expected a number, got inf (not a finite number)"),
    ({"inner": {"count": 0}}, "f.yaml: sec.inner.count: expected an integer in [1, 10], got 0"),
    ({"inner": {"cuont": 2}}, "f.yaml: sec.inner: unknown key 'cuont' (did you mean 'count'?)"),
    ({"mode": "medium"}, "f.yaml: sec.mode: unknown value 'medium'; expected one of: fast, slow"),
    ({"on": 1}, "f.yaml: sec.on: expected true or false, got 1"),
    ({"pair": [1]}, "f.yaml: sec.pair: expected at least 2 item(s), got 1"),
    ({"pair": [1, 2, 3]}, "f.yaml: sec.pair: expected at most 2 item(s), got 3"),
    ({"bands": [3, 1]}, "f.yaml: sec: bands: must increase"),
    ([1, 2], "f.yaml: sec: expected a mapping, got a list"),
])
def test_bad_values_name_file_and_key(bad, message):
    with pytest.raises(ConfigError) as e:
        from_mapping(Outer, bad, "f.yaml", "sec")
    assert str(e.value) == message


def test_config_show_prints_every_key_and_reads_back_as_the_same_config(tmp_path, capsys):
    from sportcap.cli import main
    from sportcap.pipeline import PipelineConfig

    assert main(["config", "show", "fit"]) == 0
    shown = tmp_path / "shown.yaml"
    shown.write_text(capsys.readouterr().out)
    assert PipelineConfig.load(shown) == PipelineConfig.load("fit") != PipelineConfig()
    assert "fit:" in shown.read_text() and "detector:" in shown.read_text()


def test_the_default_pipeline_file_changes_nothing():
    from sportcap.pipeline import PipelineConfig

    assert PipelineConfig.load("default") == PipelineConfig.load(None) == PipelineConfig()
