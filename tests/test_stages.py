"""The pipeline's stages and their runner (sportcap.stages): order through push and flush, the time
of each stage, and a stage added to `sportcap process` in one place."""

import json
import time

import pytest

from sportcap import stages


class Hold:
    """Gives items back in pairs (a window of 2), the last odd one at flush."""

    def __init__(self, name, log):
        self.name, self.log, self.held = name, log, []

    def push(self, item):
        self.log.append((self.name, "push", item))
        self.held.append(item)
        if len(self.held) == 2:
            out, self.held = self.held, []
            return out
        return []

    def flush(self):
        self.log.append((self.name, "flush", None))
        out, self.held = self.held, []
        return out


class Slow:
    name = "slow"

    def push(self, item):
        time.sleep(0.01)
        return [item * 10]

    def flush(self):
        return []


def test_every_item_reaches_the_end_in_order_and_flushes_go_through_the_later_stages():
    log = []
    runner = stages.Runner([Hold("a", log), stages.Each("x", lambda i: i + 100), Hold("b", log)], stages.Timings())
    outs = [runner.push(i) for i in range(5)]
    assert outs == [[], [100, 101], [], [102, 103], []]
    assert runner.flush() == [104]
    # a's flush gives 4, which b takes before its own flush
    assert log[-3:] == [("a", "flush", None), ("b", "push", 104), ("b", "flush", None)]


def test_each_stage_is_timed_under_its_name_and_the_summary_keys_stay():
    t = stages.Timings()
    runner = stages.Runner([stages.Each("detect", lambda i: i), Slow()], t)
    for item in runner.timed(range(3)):
        assert runner.push(item) == [item * 10]
    runner.flush()
    ms = t.per_frame_ms(3)
    assert list(ms)[:7] == ["ingest", "detect", "track", "pose", "export", "analytics", "read_ahead"]
    assert ms["slow"] >= 10.0 and ms["detect"] < ms["slow"] and ms["track"] == 0.0


def test_a_stage_added_to_process_sees_every_written_frame_in_order(tiny_session, tmp_path, monkeypatch):
    """What issue 32 asks of the stage interface: a new stage (here one that records what it is
    given, after the writers) is one entry in pipeline._stages, and its time is in the summary."""
    from sportcap import pipeline
    from sportcap.export.tables import read_tracks_csv

    seen = []

    class Record:
        name = "live"

        def push(self, result):
            seen.append((result.frame, result.track_ids.tolist()))
            return [result]

        def flush(self):
            return []

    build = pipeline._stages
    monkeypatch.setattr(pipeline, "_stages", lambda *a: [*build(*a), Record()])
    cfg = pipeline.PipelineConfig.from_overrides({"pose": {"enabled": False}, "analytics": {"enabled": False},
                                                  "outputs": {"rrd": False, "result_mcap": False},
                                                  "tracker": {"offline": True}})
    summary = pipeline.process(tiny_session / "session.mcap", tmp_path / "r", cfg, progress=False)
    rows = read_tracks_csv(tmp_path / "r" / "tracks.csv")
    assert [f for f, _ in seen] == sorted({f for f, _ in seen}) and len(seen) == summary["frames"]
    written = {}
    for f, tid in zip(rows["frame"].tolist(), rows["track_id"].tolist()):
        written.setdefault(f, []).append(tid)
    assert {f: ids for f, ids in seen if ids} == written
    assert "live" in json.loads((tmp_path / "r" / "summary.json").read_text())["per_stage_ms"]


def test_a_write_error_names_the_file():
    from sportcap.errors import OutputError
    from sportcap.records import FrameResult

    class Full:
        path = "out/tracks.csv"

        def write(self, result):
            raise OSError(28, "No space left on device")

    import numpy as np

    result = FrameResult(frame=0, stamp_ns=0, moving_points=np.zeros((0, 3), np.float32), point_track=np.zeros(0, np.int32),
                         track_ids=np.zeros(0, np.int64), position=np.zeros((0, 3)), velocity=np.zeros((0, 2)),
                         size=np.zeros((0, 3)), n_points=np.zeros(0, np.int64), confidence=np.zeros(0))
    with pytest.raises(OutputError, match="^out/tracks.csv: No space left on device$"):
        stages.Write([Full()]).push(result)


def test_the_stitch_stage_renames_results_and_points_with_hindsight():
    import numpy as np

    from sportcap.records import FrameResult

    class Stitcher:  # holds one frame, then gives it back with track 1 renamed 7
        held = None

        def push(self, stamp_ns, tracks, item):
            out, self.held = ([] if self.held is None else [(self.held, {1: 7, 2: 2})]), item
            return out

        def flush(self):
            return [(self.held, {1: 7, 2: 2})]

    def tracked(frame):
        k = 2
        result = FrameResult(frame=frame, stamp_ns=frame, moving_points=np.zeros((3, 3), np.float32),
                             point_track=np.array([1, 2, -1], np.int32), track_ids=np.array([1, 2], np.int64),
                             position=np.arange(k * 3.0).reshape(k, 3), velocity=np.zeros((k, 2)), size=np.ones((k, 3)),
                             n_points=np.array([1, 1]), confidence=np.ones(k))
        return stages.Tracked(frame, [], result, {1: "points of 1", 2: "points of 2"})

    stage = stages.Stitch(Stitcher())
    assert stage.push(tracked(0)) == []
    out = stage.push(tracked(1)) + stage.flush()
    assert [t.result.frame for t in out] == [0, 1]
    for t in out:  # rows in the new ids' order: 2 then 7
        assert t.result.track_ids.tolist() == [2, 7] and t.result.position[:, 0].tolist() == [3.0, 0.0]
        assert t.result.point_track.tolist() == [7, 2, -1] and t.points == {7: "points of 1", 2: "points of 2"}
