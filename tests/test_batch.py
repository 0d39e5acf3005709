"""`sportcap batch`: a manifest checked up front, logs processed as `sportcap process` would (byte for
byte where the format allows), damaged and failing logs named, a killed batch or worker resumed."""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from sportcap.batch import BatchOptions, ManifestError, load_manifest, run_batch
from sportcap.batch.job import STATE_DIR, Job, finished
from sportcap.batch.run import _lock, pipeline_config
from sportcap.cli import main
from sportcap.errors import OutputError
from sportcap.pipeline import process
from sportcap.sim.session import SimConfig, simulate

GOOD = ("s1", "s2", "s3")
# summary.json's timings, which no two runs share; every other byte of every output is compared
TIMINGS = ("seconds", "frames_per_s", "per_stage_ms")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Three small simulated basketball sessions, a log cut short (damaged) and a file that is
    no log at all, with a manifest of the five."""
    from sportcap.commands.run import default_rig

    root = tmp_path_factory.mktemp("logs")
    for seed, name in enumerate(GOOD, 1):
        simulate(SimConfig(venue="basketball", sensors=default_rig("basketball"), scenario="basketball", players=3,
                           duration_s=1.5, seed=seed, sim_rate_hz=10.0), root / name, progress=False)
    data = (root / "s1" / "session.mcap").read_bytes()
    (root / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    (root / "junk.mcap").write_text("not a log")
    lines = [f"  - {{name: {n}, log: {n}/session.mcap, gt: {n}/gt.npz}}" for n in GOOD]
    (root / "all.yaml").write_text("logs:\n" + "\n".join(lines + ["  - {log: cut.mcap}", "  - {log: junk.mcap}"]) + "\n")
    (root / "good.yaml").write_text("logs:\n" + "\n".join(lines) + "\n")
    return root


@pytest.fixture(scope="module")
def reference(logs, tmp_path_factory):
    """`sportcap process --no-pose --venue basketball` of each good log (torch threads 1, as the
    batch's workers here)."""
    out = tmp_path_factory.mktemp("reference")
    cfg = pipeline_config(load_manifest(logs / "good.yaml")[0], BatchOptions(out, venue="basketball", pose=False))
    for name in GOOD:
        process((logs / name / "session.mcap").resolve(), out / name, cfg, progress=False)
    return out


def _batch(manifest, out, *extra, env=None, wait=True):
    cmd = [sys.executable, "-m", "sportcap.cli", "batch", str(manifest), "--out", str(out), "--venue", "basketball",
           "--no-pose", "--threads", "1", "--quiet", *extra]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    return subprocess.run(cmd, check=False, capture_output=True, text=True, env=env, timeout=300)


def _rrd_content(path):
    """session.rrd's data: every chunk's entity and columns but rerun's row ids (TUIDs: time and
    random bits, drawn as each row is logged) and the recording's start time."""
    import rerun as rr

    out = []
    for chunk in rr.chunk.RrdReader(path).store().stream():
        batch = chunk.to_record_batch()
        cols = sorted((n, batch.column(n).to_pylist()) for n in batch.schema.names
                      if n not in ("rerun.controls.RowId", "RecordingInfo:start_time"))
        out.append((chunk.entity_path, chunk.is_static, cols))
    return sorted(out, key=repr)


def assert_same_outputs(ours: Path, theirs: Path):
    """Every file alike: bytes, but the .rrd files (their data) and summary.json (all but timings)."""
    names = sorted(p.name for p in theirs.iterdir())
    assert sorted(p.name for p in ours.iterdir()) == names
    assert {"tracks.csv", "tracks_mot.txt", "session.rrd", "result.mcap", "summary.json"} <= set(names)
    for name in names:
        a, b = ours / name, theirs / name
        if name.endswith(".rrd"):  # rerun row ids and start time differ run to run
            assert _rrd_content(a) == _rrd_content(b), name
        elif name == "summary.json":
            sa, sb = json.loads(a.read_text()), json.loads(b.read_text())
            assert {k: v for k, v in sa.items() if k not in TIMINGS} == {k: v for k, v in sb.items() if k not in TIMINGS}
        else:
            assert a.read_bytes() == b.read_bytes(), name


@pytest.fixture(scope="module")
def batch_run(logs, tmp_path_factory):
    out = tmp_path_factory.mktemp("batch") / "out"
    r = _batch(logs / "all.yaml", out, "--jobs", "2")
    return out, r


def test_manifest_problems_are_reported_together_before_anything_runs(logs, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"logs:\n  - {{log: {logs}/s1/session.mcap, gt: nothere.npz, colour: red}}\n"
                   f"  - {{name: session, log: {logs}/s2/session.mcap, config: nosuchconfig}}\n"
                   "  - {log: missing.mcap, calibration: rig.yaml}\n  - {gt: x.npz}\nextra: 1\n")
    with pytest.raises(ManifestError) as e:
        load_manifest(bad)
    text = str(e.value)
    for problem in ("unknown key 'extra'", "logs[0]: unknown key 'colour'", f"gt: {tmp_path}/nothere.npz: no such file",
                    "logs[0] (session) and logs[1] (session): two logs write the same output folder 'session'", "nosuchconfig: no such file, nor a name",
                    "/missing.mcap: no such file", f"calibration: {tmp_path}/rig.yaml: no such file", "logs[3]: no 'log'"):
        assert problem in text, problem
    assert len(e.value.problems) == 8 and all(p.startswith(str(bad)) or "bad.yaml" in p for p in e.value.problems)
    assert main(["batch", str(bad), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.count("sportcap batch: ") == 8 == err.count("\n"), err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_a_folder_is_every_log_in_it_named_by_its_stem(tmp_path):
    (tmp_path / "sub").mkdir()
    for p in ("a.mcap", "sub/b.mcap", ".hidden/c.mcap", "notes.txt"):
        (tmp_path / p).parent.mkdir(exist_ok=True)
        (tmp_path / p).write_bytes(b"x")
    assert [(e.name, e.log) for e in load_manifest(tmp_path)] == [("a", tmp_path / "a.mcap"), ("b", tmp_path / "sub" / "b.mcap")]
    (tmp_path / "sub" / "a.mcap").write_bytes(b"x")
    with pytest.raises(ManifestError, match="a.mcap and sub/a.mcap: two logs write the same output folder 'a'"):
        load_manifest(tmp_path)


def test_batch_finishes_the_good_logs_names_the_bad_ones_and_writes_what_process_writes(logs, reference, batch_run):
    out, r = batch_run
    assert r.returncode == 1, r.stderr
    lines = r.stdout.splitlines()
    assert any(ln.startswith("cut: damaged") and "truncated" in ln for ln in lines), r.stdout
    assert any(ln.startswith("junk: FAILED") and "junk.mcap" in ln for ln in lines), r.stdout
    assert "3 done, 1 damaged (cut), 1 failed (junk)" in lines[-1]
    report = json.loads((out / "batch.json").read_text())
    status = {rec["name"]: rec["status"] for rec in report["logs"]}
    assert status == {"s1": "done", "s2": "done", "s3": "done", "cut": "damaged", "junk": "failed"}
    assert report["jobs"] == 2 and report["threads"] == 1
    rows = (out / "batch.csv").read_text().splitlines()
    assert rows[0].startswith("name,status,") and len(rows) == 6
    for rec in report["logs"][:3]:
        assert rec["frames"] == 15 and rec["tracks"] >= 2 and rec["attempts"] == 1 and rec["peak_rss_mb"] > 0
        assert_same_outputs(out / rec["name"], reference / rec["name"])
    assert (out / "cut" / "tracks.csv").is_file()  # the damaged log's good part, as process writes it
    assert not (out / "junk").exists()
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [".batch"]  # no staging left


def test_a_rerun_skips_a_log_while_its_content_and_config_are_unchanged(logs, batch_run, tmp_path):
    out, _ = batch_run
    entry = load_manifest(logs / "good.yaml")[0]
    options = BatchOptions(out, venue="basketball", pose=False, threads=1)
    job = Job(entry.name, str(entry.log), str(out), pipeline_config(entry, options))
    assert finished(job)["status"] == "done"
    os.utime(entry.log)  # touched, not changed: hashed again, still the same
    assert finished(job) is not None
    changed = replace(job.config, tracker=replace(job.config.tracker, min_hits=job.config.tracker.min_hits + 1))
    assert finished(replace(job, config=changed)) is None
    copy = tmp_path / "s1.mcap"
    copy.write_bytes(entry.log.read_bytes()[:-1] + b"\0")  # another log's bytes under the same name
    assert finished(replace(job, log=str(copy))) is None


def test_a_second_batch_into_the_same_folder_stops(logs, tmp_path):
    with _lock(tmp_path), pytest.raises(OutputError, match="another batch"):
        run_batch(logs / "good.yaml", BatchOptions(tmp_path, venue="basketball", pose=False))


def _wait_for(predicate, proc, timeout=240.0):
    t0 = time.time()
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout
        time.sleep(0.02)


def test_a_killed_batch_run_again_processes_only_the_rest(logs, reference, tmp_path):
    out = tmp_path / "out"
    proc = _batch(logs / "good.yaml", out, "--jobs", "1", wait=False)
    # s1 is done once its record is written, just after its folder is in place (killed between the
    # two, it is processed again: a loaded machine made that gap a race of this test)
    _wait_for(lambda: (out / STATE_DIR / "s1.json").exists(), proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    staging = list(out.glob(".s2.tmp-*"))
    time.sleep(1.0)
    for d in staging:  # the worker died with the batch (the staging folder names its pid)
        pid = int(d.name.rsplit("-", 1)[1])
        status = Path(f"/proc/{pid}/status")
        assert not status.exists() or "zombie" in status.read_text(), status.read_text()
    assert not (out / "s2").exists() and not (out / "s3").exists()
    r = _batch(logs / "good.yaml", out, "--jobs", "1")
    assert r.returncode == 0, r.stderr
    recs = {rec["name"]: rec for rec in json.loads((out / "batch.json").read_text())["logs"]}
    assert [recs[n]["reused"] for n in GOOD] == [True, False, False]
    assert "s1: done by an earlier run" in r.stdout and "2 of them" not in r.stdout
    for name in GOOD:
        assert_same_outputs(out / name, reference / name)


def _kill_a_worker_mid_log(out, name, proc):
    """SIGKILL the worker processing `name`, found by its staging folder; returns its pid."""
    _wait_for(lambda: list(out.glob(f".{name}.tmp-*")), proc)
    pid = int(next(out.glob(f".{name}.tmp-*")).name.rsplit("-", 1)[1])
    os.kill(pid, signal.SIGKILL)
    return pid


def test_a_pool_worker_killed_mid_log_is_run_again_in_a_fresh_pool(logs, reference, tmp_path):
    out = tmp_path / "out"
    proc = _batch(logs / "good.yaml", out, "--jobs", "2", wait=False)
    pid = _kill_a_worker_mid_log(out, "s2", proc)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    recs = {rec["name"]: rec for rec in json.loads((out / "batch.json").read_text())["logs"]}
    assert recs["s2"]["attempts"] == 2 and not recs["s2"]["worker"].endswith(f":{pid}")
    assert "s2: done" in stdout and "after 1 lost worker" in stdout
    # s1, on the other worker, was stopped with the pool and run again without counting a try
    assert recs["s1"]["attempts"] == 1 and recs["s3"]["attempts"] == 1
    for name in GOOD:
        assert_same_outputs(out / name, reference / name)


def test_ray_engine_gives_the_same_outputs_and_retries_a_killed_worker(logs, reference, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "out"
    home = tmp_path / "home"  # Ray writes ~/.ray/auth_token when token auth is on
    home.mkdir()
    env = {**os.environ, "HOME": str(home), "RAY_AUTH_MODE": "disabled"}
    proc = _batch(logs / "good.yaml", out, "--jobs", "2", "--engine", "ray", env=env, wait=False)
    pid = _kill_a_worker_mid_log(out, "s3", proc)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    recs = {rec["name"]: rec for rec in json.loads((out / "batch.json").read_text())["logs"]}
    assert recs["s3"]["attempts"] == 2 and not recs["s3"]["worker"].endswith(f":{pid}")
    assert [recs[n]["status"] for n in GOOD] == ["done"] * 3
    for name in GOOD:
        assert_same_outputs(out / name, reference / name)
