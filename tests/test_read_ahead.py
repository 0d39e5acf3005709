"""sportcap.ingest.read_ahead: the frames of a stream read ahead in a thread, in order, bounded,
errors raised where they happened, and the source closed when the consumer stops early."""

import threading
import time

import pytest

from sportcap.ingest.read_ahead import ReadAhead


def test_items_come_in_order_and_all_of_them():
    with ReadAhead(range(1000), depth=3) as r:
        assert list(r) == list(range(1000))
    assert r.busy_s >= 0.0


def test_an_error_while_reading_is_raised_after_the_items_before_it():
    def source():
        yield from range(5)
        raise ValueError("log.mcap: truncated")

    got = []
    with pytest.raises(ValueError, match="log.mcap: truncated"), ReadAhead(source(), depth=2) as r:
        for x in r:
            got.append(x)
    assert got == [0, 1, 2, 3, 4]


def test_the_reader_stays_at_most_depth_items_ahead():
    produced = []

    def source():
        for i in range(100):
            produced.append(i)
            yield i

    with ReadAhead(source(), depth=4) as r:
        it = iter(r)
        assert next(it) == 0
        time.sleep(0.3)  # time for the thread to run as far ahead as it may
        # 4 queued, one taken, one produced and waiting for room
        assert len(produced) <= 1 + 4 + 1


def test_stopping_early_stops_the_thread_and_closes_the_source():
    closed = threading.Event()

    def source():
        try:
            yield from range(10**9)
        finally:
            closed.set()

    with ReadAhead(source(), depth=2) as r:
        for x in r:
            if x == 3:
                break
    assert closed.wait(5.0)
    assert not r._thread.is_alive()


def test_depth_must_be_positive():
    with pytest.raises(ValueError, match="depth"):
        ReadAhead([], depth=0)


def test_bench_pipeline_alternates_the_two_readers_and_compares_their_outputs(tmp_path, capsys):
    from sportcap.bench import bench_pipeline

    rows = bench_pipeline(tmp_path, players=3, duration_s=1.0, seed=5, repeats=2, config=None, threads=1)
    assert [r["variant"] for r in rows] == ["read ahead", "main thread"] * 2
    assert all(r["frames_per_s"] > 0 and set(r["per_stage_ms"]) >= {"ingest", "pose"} for r in rows)
    out = capsys.readouterr().out
    assert "median of the paired ratios" in out and "outputs byte-identical" in out


def test_bench_pipeline_against_another_config(tmp_path, capsys):
    from sportcap.bench import bench_pipeline

    cfg = tmp_path / "no_mirror.yaml"
    cfg.write_text("pose: {mirror: false}\noutputs: {rrd: false, result_mcap: false}\n")
    rows = bench_pipeline(tmp_path, players=3, duration_s=1.0, seed=5, repeats=1, config=str(cfg), threads=1, baseline="config:default")
    assert [r["variant"] for r in rows] == ["no_mirror", "default"]
    assert "outputs byte-identical (each config against its own first run)" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown baseline 'nope'"):
        bench_pipeline(tmp_path, players=3, duration_s=1.0, seed=5, repeats=1, baseline="nope")
