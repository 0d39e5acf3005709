"""The Python API (sportcap.api): sportcap.process with a config by name, path, mapping or
object, and sportcap.load_result on what it wrote (tiny_session: 20 frames, 4 players)."""

import numpy as np
import pytest

import sportcap
from sportcap.errors import ConfigError, InputError

QUICK = {"outputs": {"rrd": False, "result_mcap": False}, "analytics": {"enabled": False}}


def test_process_with_a_mapping_then_load_result(tiny_session, tiny_checkpoint, tmp_path):
    s = sportcap.process(tiny_session / "session.mcap", tmp_path / "r", {**QUICK, "venue": "basketball"},
                         checkpoint=tiny_checkpoint)
    r = sportcap.load_result(tmp_path / "r")
    assert r.summary == s and s["venue"] == "basketball" and s["frames"] == 20
    assert s["outputs"] == ["bodies.npz", "summary.json", "tracks.csv", "tracks_mot.txt"]  # what QUICK leaves on
    assert list(r.tracks.columns[:5]) == ["frame", "timestamp_ns", "track_id", "x", "y"]
    assert r.tracks["track_id"].nunique() == s["tracks"] >= 3 and r.players is None and r.team is None
    assert r.bodies["track_ids"].tolist() == sorted(r.tracks["track_id"].unique().tolist())
    assert r.bodies["joints"].shape == (s["tracks"], 20, 24, 3)
    rows = np.searchsorted(r.bodies["track_ids"], r.tracks["track_id"])
    assert np.isfinite(r.bodies["joints"][rows, r.tracks["frame"]]).all()


def test_a_named_config_and_the_keyword_overrides(tiny_session, tmp_path):
    s = sportcap.process(tiny_session / "session.mcap", tmp_path / "r", "default", venue="basketball", pose=False,
                         offline=True)
    r = sportcap.load_result(tmp_path / "r")
    assert s["pose"] is None and r.bodies is None and s["offline"] is not None
    assert {"session.rrd", "result.mcap", "players.csv"} <= set(s["outputs"]) and r.players is not None
    # the same run from a YAML path and from a PipelineConfig
    from sportcap.pipeline import PipelineConfig

    yaml_file = tmp_path / "p.yaml"
    yaml_file.write_text("venue: basketball\npose: {enabled: false}\ntracker: {offline: true}\n")
    for config in (yaml_file, PipelineConfig.load(yaml_file)):
        again = sportcap.process(tiny_session / "session.mcap", tmp_path / "again", config)
        assert sportcap.load_result(tmp_path / "again").tracks.equals(r.tracks) and again["tracks"] == s["tracks"]


def test_bad_configs_and_folders_are_one_line_errors(tiny_session, tmp_path):
    with pytest.raises(ConfigError, match="^config: pose: unknown key 'enable'"):
        sportcap.process(tiny_session / "session.mcap", tmp_path / "r", {"pose": {"enable": False}})
    with pytest.raises(ConfigError, match="nosuchconfig"):
        sportcap.process(tiny_session / "session.mcap", tmp_path / "r", "nosuchconfig")
    assert not (tmp_path / "r").exists()
    with pytest.raises(InputError, match="no summary.json"):
        sportcap.load_result(tmp_path)
