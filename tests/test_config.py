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


def test_a_key_written_twice_is_refused_naming_it_and_its_line(tmp_path):
    # Regression: configs/pipeline/sparse.yaml once named a tracker setting twice, which PyYAML
    # takes silently (the last wins). Pipeline configs and batch manifests refuse it.
    from sportcap.batch.manifest import ManifestError, load_manifest
    from sportcap.pipeline import PipelineConfig

    bad = tmp_path / "twice.yaml"
    bad.write_text("tracker:\n  high_thresh: 0.3\n  weak_min_hits: 0\n  weak_min_hits: 4\n")
    with pytest.raises(ConfigError, match=r"twice.yaml: invalid YAML: line 4: duplicate key 'weak_min_hits'"):
        PipelineConfig.load(str(bad))
    good = tmp_path / "once.yaml"
    good.write_text("tracker:\n  high_thresh: 0.3\n  weak_min_hits: 0\n")
    assert PipelineConfig.load(str(good)).tracker.weak_min_hits == 0
    manifest = tmp_path / "season.yaml"
    manifest.write_text("logs:\n  - a.mcap\nlogs:\n  - b.mcap\n")
    with pytest.raises(ManifestError, match=r"season.yaml: not valid YAML \(line 3: duplicate key 'logs'\)"):
        load_manifest(manifest, check_logs=False)
