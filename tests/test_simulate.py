"""`sportcap simulate`: files, stock readers, determinism, physics of the scene, bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from sportcap.sim.play import MIN_SEPARATION_M, _keep_apart, simulate_play
from sportcap.sim.session import SimConfig, simulate

SMALL = dict(players=5, duration_s=1.5, seed=3)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    r = simulate(SimConfig(**SMALL), out, progress=False)
    return out, r


def test_writes_every_output(session):
    out, r = session
    for name in ("session.mcap", "gt.npz", "gt_tracks.txt", "scene.json"):
        assert (out / name).stat().st_size > 0
    assert not list(out.glob(".*tmp*"))
    from sportcap.sim.sensors import load_rig

    rig = load_rig(SimConfig().sensors)
    assert r.frames == 16
    # every sweep that ends within the session, each sensor starting at its own phase
    assert r.sweeps == sum(int((1.5e9 - s.phase_ns) // s.spec.period_ns) for s in rig)
    gt = np.load(out / "gt.npz")
    N, T = 5, r.frames
    assert gt["betas"].shape == (N, 10) and gt["global_orient"].shape == (N, T, 3)
    assert gt["body_pose"].shape == (N, T, 69) and gt["transl"].shape == (N, T, 3)
    assert gt["joints"].shape == (N, T, 24, 3) and gt["timestamps_ns"].shape == (T,)
    assert np.isfinite(gt["joints"]).all() and float(gt["fps"]) == 10.0
    rows = np.loadtxt(out / "gt_tracks.txt", delimiter=",")
    assert rows.shape == (N * T, 10) and rows[:, 0].min() == 1 and rows[:, 1].max() == N
    np.testing.assert_allclose(rows[rows[:, 1] == 1, 7:10], gt["joints"][0, :, 0], atol=1e-3)
    scene = json.loads((out / "scene.json").read_text())
    assert scene["config"]["seed"] == 3 and "sportcap simulate" in scene["regenerate"]


def test_stock_mcap_readers_decode_pointcloud2_and_tf(session):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, _ = session
    stamps: dict[str, list[int]] = {}
    tf_children = set()
    with open(out / "session.mcap", "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/tf"]):
            tf_children.add(json.loads(message.data)["child_frame_id"])
    with open(out / "session.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [f"/lidar/{s}/points" for s in ("os1_west", "os1_north", "os1_east", "os1_south")]
        for schema, channel, _message, decoded in reader.iter_decoded_messages(topics=topics):
            if channel.topic.endswith("/points"):
                assert schema.name == "sensor_msgs/msg/PointCloud2"
                sensor = channel.topic.split("/")[2]
                assert decoded.header.frame_id == sensor
                assert [fl.name for fl in decoded.fields][:4] == ["x", "y", "z", "intensity"]
                stamps.setdefault(sensor, []).append(decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec)
    assert len(stamps) == 4 and tf_children == set(stamps)
    for s in stamps.values():
        assert np.all(np.diff(s) > 0)  # timestamps increase per sensor


def test_points_carry_ground_truth_labels(session):
    from sportcap.formats import lidar_mcap

    out, _ = session
    on_players = 0
    for f in lidar_mcap.read(out / "session.mcap"):
        assert f.labels is not None and len(f.labels) == len(f.points)
        body = f.labels[:, 0] >= 0
        on_players += body.sum()
        assert f.labels[body, 0].max() < 5 and f.labels[body, 1].min() >= 0 and f.labels[body, 1].max() <= 23
        assert (f.labels[~body] == -1).all()
        assert np.all(np.diff(f.time_offset_ns.astype(np.int64)) >= 0)  # firing order
    assert on_players > 200


def test_same_seed_same_session(session, tmp_path):
    out, _ = session
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        simulate(SimConfig(**SMALL), tmp_path, progress=False)
        # regression: simulate left torch on one thread, and the demo's pose stage, run next in the
        # same process, at about 60 % of its speed
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)
    a, b = np.load(out / "gt.npz"), np.load(tmp_path / "gt.npz")
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k])
    from sportcap.formats import lidar_mcap

    for fa, fb in zip(lidar_mcap.read(out / "session.mcap"), lidar_mcap.read(tmp_path / "session.mcap")):
        assert fa.sensor == fb.sensor and fa.stamp_ns == fb.stamp_ns
        np.testing.assert_array_equal(fa.points, fb.points)


def test_bodies_keep_bone_lengths_and_stand_on_the_ground(session, body):
    out, _ = session
    gt = np.load(out / "gt.npz")
    J = gt["joints"]
    thigh = np.linalg.norm(J[:, :, 4] - J[:, :, 1], axis=-1)
    assert thigh.std(axis=1).max() < 1e-4
    N, T = J.shape[:2]
    f = lambda a: torch.as_tensor(a.reshape(N * T, -1))  # noqa: E731
    with torch.no_grad():
        v = body(f(gt["global_orient"]), f(gt["body_pose"]), torch.as_tensor(gt["betas"]).repeat_interleave(T, 0), f(gt["transl"])).vertices
    lowest = v[..., 2].min(1).values.numpy()
    # a foot on the ground most of the time; running has flight phases, nobody sinks in
    p5, p50, p95 = np.percentile(lowest, [5, 50, 95])
    assert p5 > -0.04 and abs(p50) < 0.05 and p95 < 0.15, (p5, p50, p95)
    np.testing.assert_allclose(v.numpy().reshape(N, T, -1, 3)[:, :, :, :].mean(2)[..., :2], J[:, :, 0, :2], atol=0.35)


def test_play_moves_like_people():
    for scenario, n, field in (("open", 25, (105, 68)), ("corner", 12, (105, 68)), ("basketball", 10, (28, 15))):
        tr = simulate_play(scenario, n, 40.0, field, seed=11)
        v = tr.velocity
        speed = np.linalg.norm(v, axis=-1)
        accel = np.linalg.norm(np.gradient(v, tr.times, axis=1), axis=-1)
        assert speed.max() < 10.0 and np.percentile(accel, 99) < 7.5
        assert np.mean(speed < 4.0) > 0.7  # mostly walking and jogging
        if scenario == "open":
            assert speed.max() > 7.5  # somebody sprints
        if scenario == "corner":
            d = np.linalg.norm(tr.position[:, None] - tr.position[None], axis=-1)
            d[np.arange(n), np.arange(n)] = np.inf
            assert np.mean(d.min(1) < 0.7) > 0.15  # players in contact
        assert (np.abs(tr.position[..., 0]) <= field[0] / 2 + 1.5).all()
        gap = np.linalg.norm(tr.position[:, None] - tr.position[None], axis=-1)[np.triu_indices(n, 1)]
        assert gap.min() > MIN_SEPARATION_M - 0.01, scenario  # regression: corner seed 101 had a pair 0.02 m apart


def test_players_in_contact_are_pushed_apart_not_through_each_other():
    pos = np.array([[0.0, 0.0], [0.1, 0.0], [5.0, 5.0], [5.0, 5.0]])
    out = _keep_apart(pos, 0.35)
    np.testing.assert_allclose(out[:2], [[-0.125, 0.0], [0.225, 0.0]], atol=1e-12)  # half each, along their line
    assert np.linalg.norm(out[2] - out[3]) == pytest.approx(0.35) and out[2:].mean(0) == pytest.approx([5.0, 5.0])
    far = np.array([[0.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(_keep_apart(far, 0.35), far)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--venue", "moon"], "moon"),
        (["--sensors", "nope-rig"], "nope-rig"),
        (["--players", "0"], "--players"),
    ],
)
def test_bad_input_gives_one_clear_line(tmp_path, args, needle):
    r = subprocess.run([sys.executable, "-m", "sportcap.cli", "simulate", "--duration", "0.3", "--out", str(tmp_path), *args], capture_output=True, text=True)
    assert r.returncode == 1 and needle in r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2  # the message (warp may add a CUDA notice)


@pytest.mark.parametrize("command", [["simulate", "--out", "unused"], ["bench", "motion"]])
def test_a_bad_duration_is_named_by_every_command(command):
    r = subprocess.run([sys.executable, "-m", "sportcap.cli", *command, "--duration", "-1"], capture_output=True, text=True)
    assert r.returncode == 1 and "--duration must be positive" in r.stderr  # bench motion said "negative dimensions are not allowed"
    assert len(r.stderr.strip().splitlines()) <= 2


def test_bad_rig_key_and_motions_path(tmp_path):
    rig = tmp_path / "rig.yaml"
    rig.write_text("sensors:\n  - name: a\n    preset: os1-64-1024\n    pose: {x: 0, y: 0, z: 5, yaw_dg: 3}\n")
    r = subprocess.run([sys.executable, "-m", "sportcap.cli", "simulate", "--sensors", str(rig), "--duration", "0.3", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 1 and "yaw_dg" in r.stderr and "rig.yaml" in r.stderr
    empty = tmp_path / "no_mocap"
    empty.mkdir()
    (empty / "readme.txt").write_text("nothing here")
    r = subprocess.run([sys.executable, "-m", "sportcap.cli", "simulate", "--motions", str(empty), "--duration", "0.3", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 1 and "no_mocap" in r.stderr and "no usable motion" in r.stderr


def test_every_sweep_is_cast_in_full(session):
    """Regression: a sweep starting on the sample where the previous one ended lost its first rays."""
    from sportcap.formats import lidar_mcap

    out, _ = session
    counts: dict[str, list[int]] = {}
    for f in lidar_mcap.read(out / "session.mcap"):
        counts.setdefault(f.sensor, []).append(len(f.points))
        t = np.sort(f.time_offset_ns.astype(np.int64))
        assert t[0] < 2e6 and t[-1] > 97e6  # returns from the start to the end of the 100 ms sweep
    for c in counts.values():
        assert min(c) > 0.95 * max(c)


def test_rerun_opens_the_session(session, tmp_path):
    """`rerun session.mcap` works: rerun's own MCAP importer turns every sensor's points into an entity."""
    import os
    import shutil

    rerun = shutil.which("rerun")
    if rerun is None:
        pytest.skip("the rerun CLI is not on PATH")
    out, _ = session
    env = {**os.environ, "HOME": str(tmp_path)}  # rerun writes its settings on first use
    rrd = tmp_path / "s.rrd"
    subprocess.run([rerun, "mcap", "convert", str(out / "session.mcap"), "-o", str(rrd)], env=env, check=True, capture_output=True, timeout=120)
    stats = subprocess.run([rerun, "rrd", "stats", str(rrd)], env=env, capture_output=True, text=True, check=True, timeout=120)
    text = stats.stdout + stats.stderr
    for sensor in ("os1_west", "os1_north", "os1_east", "os1_south"):
        assert f"/lidar/{sensor}/points" in text


def test_a_session_knows_its_simulator_version(session, tmp_path):
    from sportcap.sim.session import SIMULATOR_VERSION, is_current

    out, _ = session
    assert is_current(out)
    scene = json.loads((out / "scene.json").read_text())
    assert scene["versions"]["simulator"] == SIMULATOR_VERSION
    stale = tmp_path / "stale"
    stale.mkdir()
    (stale / "gt.npz").write_bytes((out / "gt.npz").read_bytes())
    scene["versions"].pop("simulator")  # written before versions were recorded: bench tracking simulates it again
    (stale / "scene.json").write_text(json.dumps(scene))
    assert not is_current(stale) and not is_current(tmp_path / "nothing")
