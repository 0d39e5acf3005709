"""The analyst's views: session.rrd's layout and entities read back with rerun's RrdReader, the
team layer (analytics.rrd), result.mcap's plot channels and its Foxglove layout read back with
the mcap reader, and the pure parts (pitch lines, the camera, the background, speed and distance)
against reference values."""

import json

import numpy as np
import pytest

rr = pytest.importorskip("rerun")
pytest.importorskip("foxglove")
from mcap.reader import make_reader
from test_export import PERIOD_NS, SENSORS, synthetic

from sportcap.errors import InputError
from sportcap.export import TracksCsvWriter
from sportcap.export.foxglove_mcap import PLAYERS_TOPIC, FoxgloveWriter, foxglove_layout
from sportcap.export.motion import TrackMotion
from sportcap.export.rerun_layout import broadcast_eye
from sportcap.export.rerun_log import RerunWriter
from sportcap.export.rerun_teams import TEAM_RGB, player_label, write_team_recording
from sportcap.export.scene import StaticBackground, background_cloud, pitch_lines

N_FRAMES = 30


def _read(path, blueprint: bool = False) -> dict:
    """{(entity, static): {column: [values of every row]}} of the recording (or its blueprint)."""
    reader = rr.chunk.RrdReader(path)
    store = reader.store(store=reader.blueprints()[0]) if blueprint else reader.store()
    out: dict = {}
    for chunk in store.stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault((chunk.entity_path, chunk.is_static), {})
        for name in batch.schema.names:
            cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


@pytest.fixture(scope="module")
def frames():
    # ids 1-6, then 7-12 from frame 15: tracks start and end inside the session
    return list(synthetic(N_FRAMES, n_tracks=6, n_points=300, skeleton_every=2, id_period=15))


@pytest.fixture(scope="module")
def session(frames, tmp_path_factory):
    out = tmp_path_factory.mktemp("views")
    background = np.random.default_rng(1).uniform([-50, -30, 0], [50, 30, 0.1], (4000, 3))
    lines = pitch_lines("football", 105, 68)
    with RerunWriter(out / "session.rrd", background, lines, recording_id="views-test") as w, \
            TracksCsvWriter(out / "tracks.csv") as t:
        for r in frames:
            w.write(r)
            t.write(r)
    return out


def test_layout_is_an_analysts(session):
    bp = _read(session / "session.rrd", blueprint=True)
    views = {cols["ViewBlueprint:display_name"][0][0]: (path, cols["ViewBlueprint:class_identifier"][0][0],
                                                        cols["ViewBlueprint:space_origin"][0][0])
             for (path, _), cols in bp.items() if "ViewBlueprint:class_identifier" in cols}
    kinds = {name: kind for name, (_, kind, _) in views.items()}
    assert kinds["Pitch"] == "3D" and kinds["Speed (m/s)"] == "TimeSeries" and kinds["Players"] == "Dataframe"
    assert views["Speed (m/s)"][2] == "/analytics/speed" and views["Players"][2] == "/analytics/table"
    eye = bp[(views["Pitch"][0] + "/EyeControls3D", False)]
    x, y, z = eye["EyeControls3D:position"][0][0]
    assert x == pytest.approx(0) and y < -34 and z > 20  # behind a touchline, raised, on the halfway line
    assert eye["EyeControls3D:look_target"][0][0] == pytest.approx([0, 0, 0], abs=1e-3)
    assert bp[(views["Pitch"][0] + "/LineGrid3D", False)]["LineGrid3D:visible"] == [[False]]
    # beside the 3D view: the root container is a row whose first item is the 3D view
    root = next(c for (p, _), c in bp.items() if "ContainerBlueprint:col_shares" in c)
    assert root["ContainerBlueprint:contents"][0][0] == views["Pitch"][0].lstrip("/")
    panel = {**bp[("/time_panel", False)], **bp[("/time_panel", True)]}
    assert panel["TimePanelBlueprint:timeline"] == [["frame"]]
    assert panel["TimePanelBlueprint:play_state"] == [[1]]  # paused


def test_entities(session, frames):
    data = _read(session / "session.rrd")
    n = len(frames)
    # the background and the pitch once, static; the viewer draws them under every frame
    assert len(data[("/venue/background", True)]["Points3D:positions"]) == 1
    assert ("/venue/background", False) not in data and ("/venue/outline", False) not in data
    strips = data[("/venue/outline", True)]["LineStrips3D:strips"][0]
    assert len(strips) == len(pitch_lines("football", 105, 68))
    # per frame, one label per player and no other text: the joints' names are hover-only
    labels = data[("/tracks/labels", False)]["Points3D:labels"]
    assert [sorted(x) for x in labels] == [sorted(f"#{t}" for t in r.track_ids.tolist()) for r in frames]
    texty = {path for (path, static), cols in data.items() if not static and any(c.endswith(":labels") for c in cols)}
    assert texty == {"/tracks/labels"}
    for tid in range(1, 13):
        style = data[(f"/players/{tid}/skeleton", True)]
        assert style["Points3D:show_labels"] == [[False]] and style["Points3D:keypoint_ids"][0] == list(range(24))
        per_frame = set(data[(f"/players/{tid}/skeleton", False)])
        assert per_frame <= {"Points3D:positions", "frame", "time", "rerun.controls.RowId", "Clear:is_recursive"}
    assert len(data[("/players", True)]["AnnotationContext:context"]) == 1
    # the time series: speed = |v|, distance = its trapezoid integral, per player from his first frame
    frame_of = {}
    for r in frames:
        for tid, v in zip(r.track_ids.tolist(), r.velocity):
            frame_of.setdefault(tid, []).append((r.frame, float(np.hypot(*v))))
    for tid, rows in frame_of.items():
        speed = data[(f"/analytics/speed/{tid}", False)]
        assert speed["frame"] == [f for f, _ in rows]
        np.testing.assert_allclose(np.concatenate(speed["Scalars:scalars"]), [s for _, s in rows], rtol=1e-6)
        s = np.array([s for _, s in rows])
        expected = np.concatenate([[0], np.cumsum((s[1:] + s[:-1]) / 2 * PERIOD_NS / 1e9)])
        distance = np.concatenate(data[(f"/analytics/distance/{tid}", False)]["Scalars:scalars"])
        np.testing.assert_allclose(distance, expected, rtol=1e-6)
        assert data[(f"/analytics/speed/{tid}", True)]["SeriesLines:names"] == [[f"#{tid}"]]
        table = data[(f"/analytics/table/{tid}", False)]
        np.testing.assert_allclose(np.concatenate(table["distance_m"]), expected, atol=0.005)
    assert min(data[("/tracks/boxes", False)]["frame"]) == frames[0].frame
    assert len(data[("/tracks/boxes", False)]["frame"]) == n


def _result_folder(session, teams: bool = True):
    """session's folder with players.csv (ids 1-6 home jersey = 10 + id, 7-11 away, 12 other) and team.csv."""
    rows = ["track_id,team,jersey,name"] + [f"{t},home,{10 + t},{'Keeper' if t == 1 else ''}" for t in range(1, 7)]
    rows += [f"{t},away,{t},"for t in range(7, 12)] + ["12,other,,"]
    (session / "players.csv").write_text("\n".join(rows) + "\n")
    if teams:
        lines = ["frame,timestamp_ns,t_s,team,players,width_m,length_m,defensive_line_m"]
        lines += [f"{f},0,0,{team},6,{20 + f},{30 + f},{10.5}" for f in range(N_FRAMES) for team in ("away", "home")]
        (session / "team.csv").write_text("\n".join(lines) + "\n")
    return session


def test_team_recording(session, frames, tmp_path):
    folder = _result_folder(session)
    s = write_team_recording(folder, tmp_path)
    assert s["frames"] == N_FRAMES and s["players"] == 12 and s["teams"] == ["away", "home", "other"]
    (entry,) = rr.chunk.RrdReader(tmp_path / "analytics.rrd").recordings()
    assert (entry.application_id, entry.recording_id) == ("sportcap", "views-test")  # opens as one recording
    data = _read(tmp_path / "analytics.rrd")
    labels = data[("/tracks/labels", False)]["Points3D:labels"]
    assert labels[0] == [f"H{10 + t}{' Keeper' if t == 1 else ''} #{t}" for t in frames[0].track_ids.tolist()]
    last = frames[-1].track_ids.tolist()
    assert labels[-1] == [player_label(t, *(("away", t, "") if t < 12 else ("other", None, ""))) for t in last]
    assert "#12" in labels[-1]
    # the whole row again (the viewer draws a time's newest row): positions above the heads too
    heads = np.array(data[("/tracks/labels", False)]["Points3D:positions"][0])
    np.testing.assert_allclose(heads, np.column_stack([frames[0].position[:, :2], frames[0].position[:, 2] + 0.35]),
                               atol=1e-4)
    assert ("/tracks/boxes", False) not in data  # the boxes keep their track colours: no partial rows
    home = np.uint32(int.from_bytes(bytes([*TEAM_RGB["home"], 255]), "big"))
    assert data[("/players/1/skeleton", True)]["Points3D:colors"] == [[home]]
    shapes = data[("/teams/home/shape", False)]
    assert len(shapes["frame"]) == N_FRAMES
    ring = np.array(next(s for s in shapes["LineStrips3D:strips"] if s)[0])
    assert np.allclose(ring[0], ring[-1]) and len(ring) >= 4  # a closed hull
    xy = frames[0].position[:, :2]
    assert np.all(ring[:, 0] <= xy[:, 0].max() + 1e-4) and np.all(ring[:, 0] >= xy[:, 0].min() - 1e-4)
    width = data[("/analytics/team/home/width_m", False)]
    assert np.concatenate(width["Scalars:scalars"]).tolist() == [20.0 + f for f in width["frame"]]
    with pytest.raises(InputError, match="players.csv"):
        (folder / "players.csv").unlink()
        write_team_recording(folder, tmp_path / "none")
    assert not (tmp_path / "none" / "analytics.rrd").exists()


def test_pitch_lines():
    lines = pitch_lines("football", 105, 68)
    pts = np.vstack(lines)
    assert np.all(np.abs(pts[:, 0]) <= 52.5 + 1e-5) and np.all(np.abs(pts[:, 1]) <= 34 + 1e-5)  # all on the field
    assert len(lines) == 16  # field, halfway, circle, spot, 2 x (penalty and goal areas, spot, arc, 2 corners)
    circle = lines[2]
    np.testing.assert_allclose(np.hypot(circle[:, 0], circle[:, 1]), 9.15, atol=1e-5)
    box = lines[4]  # the first penalty area
    np.testing.assert_allclose(np.unique(box[:, 0]), [-52.5, -36.0], atol=1e-5)
    np.testing.assert_allclose(np.unique(np.abs(box[:, 1])), [20.16], atol=1e-5)
    arc = lines[7]
    assert np.all(arc[:, 0] >= -36.0 - 1e-4)  # outside the penalty area, towards the halfway line
    np.testing.assert_allclose(np.hypot(arc[:, 0] + 41.5, arc[:, 1]), 9.15, atol=1e-5)
    court = pitch_lines("basketball", 28, 15)
    assert len(court) == 1 and court[0].shape == (5, 3)


def test_broadcast_eye_sees_the_whole_field():
    eye = broadcast_eye((-52.5, 52.5, -34, 34))
    position = np.array(eye.position.as_arrow_array().to_pylist()[0])
    target = np.array(eye.look_target.as_arrow_array().to_pylist()[0])
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0, 0, 1])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_y, aspect = np.tan(np.radians(55) / 2), 1.3  # rerun's default field of view, the view's shape
    for corner in [(-52.5, -34, 0), (52.5, -34, 0), (-52.5, 34, 0), (52.5, 34, 0)]:
        d = np.array(corner) - position
        depth = d @ forward
        assert depth > 0
        assert abs(d @ right) / depth < tan_y * aspect and abs(d @ up) / depth < tan_y, corner


def test_background_cloud():
    rng = np.random.default_rng(3)
    ground = np.column_stack([rng.uniform(-10, 10, (20000, 2)), rng.uniform(0, 0.05, 20000)])
    player = np.column_stack([rng.normal([2, 3], 0.2, (500, 2)), rng.uniform(0, 1.8, 500)])
    cloud = background_cloud(np.vstack([ground, player]), np.array([[2.0, 3.0]]), voxel_m=0.5, clear_m=1.0)
    # the player is gone (a voxel's mean moves less than half a voxel)
    assert np.all(np.hypot(cloud[:, 0] - 2, cloud[:, 1] - 3) > 0.5)
    assert 0.8 * 40 * 40 < len(cloud) <= 41 * 41  # about one point per 0.5 m cell of the 20 x 20 m ground
    again = background_cloud(np.vstack([ground, player]), np.array([[2.0, 3.0]]), 0.5, 1.0)
    np.testing.assert_array_equal(cloud, again)  # the same input, the same cloud
    # the picker: the first frame's still points, cleared where the first detections are
    pick = StaticBackground(frames=3, voxel_m=0.5, clear_m=1.0)
    pts = np.vstack([ground, player])
    moving = np.arange(len(ground), len(pts))[:100]  # the detector called a few of the player's points moving
    assert pick.push(pts, moving, np.zeros((0, 2))) is None
    out = pick.push(pts + 100, [], np.array([[2.0, 3.0]]))  # later frames' points are not used
    assert len(out) == len(cloud) and np.all(np.abs(out) < 20)
    assert pick.push(pts, [], np.array([[2.0, 3.0]])) is None and pick.finish() is None  # once
    short = StaticBackground(frames=5)
    assert short.push(ground, [], np.zeros((0, 2))) is None and len(short.finish()) > 0  # a log shorter than the wait


def test_track_motion():
    m = TrackMotion(max_gap_s=1.0, forget_s=60.0)
    v = np.array([[3.0, 4.0]])  # 5 m/s
    got = [m.update(i * PERIOD_NS, [7], v)[1][0] for i in range(11)]
    np.testing.assert_allclose(got, 0.5 * np.arange(11))  # 5 m/s for 0.1 s a frame
    assert m.update(10 * PERIOD_NS + 2 * 10**9, [7], v)[1][0] == pytest.approx(5.0)  # a 2 s gap counts nothing
    speed, dist = m.update(10 * PERIOD_NS + 21 * 10**8, [7, 8], np.array([[0.0, 0.0], [np.nan, 1.0]]))
    assert speed[0] == 0 and dist[0] == pytest.approx(5.0 + 0.25) and np.isnan(dist[1])
    for i in range(200):  # 7 is never seen again: forgotten after 60 s
        m.update(10**11 + i * 10**9, [9], v)
    assert len(m) == 1


@pytest.fixture(scope="module")
def mcap_result(frames, tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap")
    with FoxgloveWriter(out / "result.mcap", SENSORS, venue_outline=pitch_lines("football", 105, 68),
                        layout_path=out / "foxglove_layout.json") as w:
        for r in frames:
            w.write(r)
    return out


def test_mcap_plot_channels(mcap_result, frames):
    with open(mcap_result / "result.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        messages = [(c.topic, m) for _, c, m in reader.iter_messages()]
    encoding, schema = channels[PLAYERS_TOPIC]
    assert encoding == "json" and schema.encoding == "jsonschema" and schema.name == "sportcap.PlayerMotion"
    players = [json.loads(m.data) for t, m in messages if t == PLAYERS_TOPIC]
    assert [m.log_time for t, m in messages if t == PLAYERS_TOPIC] == [r.stamp_ns for r in frames]
    motion = TrackMotion()
    for msg, r in zip(players, frames):
        speed, dist = motion.update(r.stamp_ns, r.track_ids, r.velocity)
        assert [p["track_id"] for p in msg["players"]] == r.track_ids.tolist()
        np.testing.assert_allclose([p["speed_mps"] for p in msg["players"]], speed, atol=1e-4)
        np.testing.assert_allclose([p["distance_m"] for p in msg["players"]], dist, atol=1e-4)
        np.testing.assert_allclose([[p["x"], p["y"]] for p in msg["players"]], r.position[:, :2], atol=1e-4)
        assert msg["timestamp"]["sec"] * 10**9 + msg["timestamp"]["nsec"] == r.stamp_ns
    venue = [m for t, m in messages if t == "/venue"]
    assert len(venue) == 1 and channels["/venue"][1].name == "foxglove.SceneUpdate"


def _leaves(node):
    return [node] if isinstance(node, str) else _leaves(node["first"]) + _leaves(node["second"])


def test_foxglove_layout(mcap_result, frames):
    layout = json.loads((mcap_result / "foxglove_layout.json").read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)  # every panel placed, none missing
    assert {"globalVariables", "userNodes", "playbackConfig"} <= set(layout)
    with open(mcap_result / "result.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert set(panels["3D!pitch"]["topics"]) <= topics and panels["3D!pitch"]["followTf"] == "venue"
    assert panels["Table!players"]["topicPath"].split(".")[0] in topics
    seen = {t for r in frames for t in r.track_ids.tolist()}
    for name in ("Plot!speed", "Plot!distance"):
        paths = [p["value"] for p in panels[name]["paths"]]
        assert len(paths) == len(seen)  # 12 tracks, under the layout's limit of 30
        for p in paths:
            topic, _, rest = p.partition(".")
            assert topic in topics and rest.startswith("players[:]{track_id==")
            assert int(rest.split("==")[1].split("}")[0]) in seen
    assert len(foxglove_layout(list(range(5)))["configById"]["Plot!speed"]["paths"]) == 5


def test_rrd_bad_team_inputs(session, tmp_path):
    folder = tmp_path / "r"
    folder.mkdir()
    with pytest.raises(InputError, match="session.rrd"):
        write_team_recording(folder)
    (folder / "session.rrd").write_bytes(b"not a recording")
    (folder / "players.csv").write_text("track_id,team\n1,home\n")
    (folder / "tracks.csv").write_text((session / "tracks.csv").read_text())
    with pytest.raises(InputError, match="not a readable rerun recording"):
        write_team_recording(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["players.csv", "session.rrd", "tracks.csv"]
