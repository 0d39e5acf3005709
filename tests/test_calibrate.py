"""`sportcap calibrate`: floor fits, planar registration, the pose graph, marks, and the whole
command on a short simulated basketball session started from poses off by up to 1 m and 5 degrees."""

import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from sportcap.calibrate import calibrate, check, read_marks
from sportcap.calibrate.graph import PoseGraph
from sportcap.calibrate.ground import fit_ground, level
from sportcap.calibrate.register import facing, planar_align, sample_venue
from sportcap.calibrate.static import static_points
from sportcap.errors import ConfigError, InputError
from sportcap.formats import lidar_mcap
from sportcap.ingest import read_calibration
from sportcap.records import SensorFrame, SensorPose
from sportcap.sim.session import SimConfig, simulate
from sportcap.venue import load_venue

RNG = np.random.default_rng(0)


def _T(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _errors(est: SensorPose, true: SensorPose) -> tuple[float, float]:
    return (
        float(np.linalg.norm(est.translation - true.translation) * 100),
        float(np.degrees(Rotation.from_matrix(est.rotation @ true.rotation.T).magnitude())),
    )


def perturb(poses, seed, max_m=1.0, max_deg=5.0):
    rng = np.random.default_rng(seed)
    out = {}
    for s, p in sorted(poses.items()):
        d, axis = rng.normal(size=3), rng.normal(size=3)
        d *= max_m / np.linalg.norm(d)  # the largest offsets asked for
        turn = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(max_deg)).as_matrix()
        out[s] = SensorPose(s, p.translation + d, turn @ p.rotation)
    return out


# --- the floor ----------------------------------------------------------------------------------


def _floor(n=20000, extent=40.0):
    xy = RNG.uniform(-extent, extent, (n, 2))
    return np.column_stack([xy, RNG.normal(0, 0.02, n)])


def test_the_floor_is_found_under_a_dense_bank_and_a_platform():
    sensor = np.array([0.0, 0.0, 5.0])
    R = Rotation.from_euler("xyz", [2.0, -3.0, 40.0], degrees=True).as_matrix()  # sensor -> venue
    floor = _floor()
    xy = RNG.uniform([2, -6], [8, 6], (30000, 2))  # a bank right under the sensor: denser than the pitch
    bank = np.column_stack([xy, 0.5 + 0.4 * (xy[:, 0] - 2)])
    plate = np.column_stack([RNG.uniform(-0.7, 0.7, (3000, 2)), np.full(3000, 4.9)])  # its own mount, 0.1 m below it
    venue = np.concatenate([floor, bank, plate])
    sensor_pts = (venue - sensor) @ R  # R^T (p - t)
    start = Rotation.from_euler("y", 4.0, degrees=True).as_matrix() @ R  # 4 degrees off
    g = fit_ground(sensor_pts, start, sensor + [0.5, 0.5, 1.0])
    assert abs(g.height - 5.0) < 0.01
    Rl, tl = level(start, sensor + [0.5, 0.5, 1.0], g)
    assert np.degrees(np.arccos(min((Rl @ g.normal)[2], 1.0))) < 1e-4  # levelled
    tilt = np.degrees(np.arccos(np.clip((Rl @ R.T)[2, 2], -1, 1)))
    assert tilt < 0.02 and abs(tl[2] - 5.0) < 0.01


# --- planar registration to the venue ----------------------------------------------------------


def _post_returns(sensor: np.ndarray, centre: np.ndarray, r: float = 0.06, n: int = 200) -> np.ndarray:
    """Returns off the face of a vertical post (radius r) that a sensor at `sensor` sees."""
    to = sensor[:2] - centre[:2]
    a0 = np.arctan2(to[1], to[0])
    a = a0 + RNG.uniform(-1.2, 1.2, n)
    z = RNG.uniform(0.2, 2.4, n)
    return np.column_stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a), z])


def test_registration_to_the_venue_fits_the_posts_front_not_their_back():
    venue = load_venue("football")
    sensor = np.array([-58.5, 0.0, 6.0])
    posts = [np.array([-52.5, -3.72]), np.array([-52.5, 3.72]), np.array([-52.5, 0.0])]
    pts = np.concatenate([_post_returns(sensor, p) for p in posts[:2]])
    R = Rotation.from_euler("y", 8.0, degrees=True).as_matrix()
    src = (pts - sensor) @ R
    target = facing(sample_venue(venue), sensor)
    for dx in (0.0, 0.09, 0.3):  # 9 cm: where the back of the 12 cm posts fit the front's returns
        start = _T(Rotation.from_euler("z", 1.0, degrees=True).as_matrix() @ R, sensor + [dx, 0.1, 0.0])
        fit = planar_align(target, src, start)
        assert np.linalg.norm(fit.T[:3, 3] - sensor) < 0.01 and fit.inliers == len(src), (dx, fit.T[:3, 3])
        assert np.degrees(Rotation.from_matrix(fit.T[:3, :3] @ R.T).magnitude()) < 0.02
        assert np.allclose(fit.T[2, 3], 6.0) and np.allclose(fit.T[2, :3], start[2, :3])  # the floor's terms kept


# --- the pose graph ------------------------------------------------------------------------------


def test_pose_graph_places_a_sensor_the_venue_misses_through_its_neighbour():
    start = np.array([[0.0, 0.0, 0.0], [0.0, 10.5, 0.3]])  # b starts 0.5 m and 0.3 m off
    g = PoseGraph(start)
    g.unary(0, np.array([0.0, 0.0, 0.0]), np.diag([1e6, 1e6, 1e6]))
    # b seen from a: 10 m ahead, turned 2 degrees
    g.pair(1, 0, np.array([np.radians(2.0), 10.0, 0.0]), np.array([0.0, 0.0, 0.0]), np.diag([1e5, 1e5, 1e5]))
    solved, sd = g.solve()
    assert np.allclose(solved[1], [np.radians(2.0), 10.0, 0.0], atol=1e-3)
    assert sd[0, 1] < sd[1, 1] < 0.01


def test_marks_alone_place_a_levelled_sensor():
    start = np.array([[0.0, 3.0, -2.0]])
    g = PoseGraph(start)
    yaw, pos = np.radians(4.0), np.array([2.5, -1.0])
    c, s = np.cos(yaw), np.sin(yaw)
    for p in ([10.0, 0.0], [0.0, 10.0], [-5.0, 5.0]):  # xy in the levelled start, from the sensor
        rel = np.array(p)
        g.mark(0, rel, np.array([[c, -s], [s, c]]) @ rel + pos, sigma_m=0.05)
    solved, _ = g.solve()
    assert np.allclose(solved[0], [yaw, *pos], atol=2e-3)  # the 1 m, 5 degree prior pulls by a mm


def test_marks_file_errors_name_the_file_and_key(tmp_path):
    f = tmp_path / "marks.yaml"
    f.write_text(yaml.safe_dump({"marks": [{"sensor": "a", "point": [1, 2, 3], "venue": [4, 5, 6]}], "sigma_m": 0.02}))
    marks, sigma = read_marks(f)
    assert marks[0].sensor == "a" and sigma == 0.02 and marks[0].venue.tolist() == [4, 5, 6]
    f.write_text(yaml.safe_dump({"marks": [{"sensor": "a", "point": [1, 2]}]}))
    with pytest.raises(ConfigError, match=r"marks\.yaml: marks\[0\]: needs sensor, point"):
        read_marks(f)
    f.write_text("marks: [")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_marks(f)
    # a key written twice (PyYAML would keep the last silently) is refused with its line
    f.write_text("marks:\n  - {sensor: a, point: [1, 2, 3], venue: [4, 5, 6]}\nmarks:\n  - {sensor: b, point: [1, 2, 3], venue: [4, 5, 6]}\n")
    with pytest.raises(ConfigError, match=r"marks\.yaml: not valid YAML \(line 3: duplicate key 'marks'\)"):
        read_marks(f)


def test_a_calibration_naming_a_sensor_twice_is_refused(tmp_path):
    # A sensor's block copied and not renamed: PyYAML keeps the last pose and drops the other
    # sensor's silently; the reader names the file, the line and the sensor.
    pose = "{translation: [0, 0, 5], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}"
    f = tmp_path / "calib.yaml"
    f.write_text(f"sensors:\n  north: {pose}\n  south: {pose}\n")
    assert sorted(read_calibration(f)) == ["north", "south"]
    f.write_text(f"sensors:\n  north: {pose}\n  north: {pose}\n")
    with pytest.raises(InputError, match=r"calib\.yaml: not valid YAML \(line 3: duplicate key 'north'\)"):
        read_calibration(f)


# --- the static scene ----------------------------------------------------------------------------


def test_static_points_keep_the_floor_behind_a_crossing_player_and_a_player_standing_still():
    rings, cols = 16, 360
    el = np.radians(np.linspace(-25, -5, rings))
    az = np.radians(np.arange(cols))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    ring = np.repeat(np.arange(rings), cols)
    floor_r = 4.0 / -d[:, 2]

    def sweep(k):
        r = floor_r.copy()
        r[(np.abs(np.degrees(np.arctan2(d[:, 1], d[:, 0])) - 3 * k) < 2)] = 5.0  # a player crossing
        r[np.abs(np.degrees(np.arctan2(d[:, 1], d[:, 0])) + 90) < 2] = 6.0  # one standing
        return SensorFrame("s", k * 100_000_000, d * r[:, None], np.ones(len(r)), np.zeros(len(r), np.uint32), ring)

    pts = static_points((sweep(k) for k in range(10)), 10)["s"]
    r = np.linalg.norm(pts, axis=1)
    azd = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    crossing = (azd > 1) & (azd < 25)
    assert len(pts) == len(d) and np.allclose(r[crossing], (4.0 / -pts[crossing, 2] * r[crossing]), rtol=1e-5)
    assert np.allclose(r[np.abs(azd + 90) < 1.5], 6.0)  # still through every sweep: static


# --- the command on a simulated rig -------------------------------------------------------------


@pytest.fixture(scope="module")
def court(tmp_path_factory):
    out = tmp_path_factory.mktemp("court")
    simulate(
        SimConfig(
            venue="basketball", sensors="basketball-2x-os1-64", players=2, duration_s=1.0, seed=5, scenario="basketball"
        ),
        out,
        progress=False,
    )
    return out / "session.mcap"


def test_basketball_rig_recovered_from_1_m_and_5_degrees_off(court):
    true = lidar_mcap.read_poses(court)
    cal = calibrate(lidar_mcap.read(court), perturb(true, 3), load_venue("basketball"), n_sweeps=8)
    for s, p in true.items():
        dt, dr = _errors(cal.poses[s], p)
        assert dt < 3.0 and dr < 0.2, (s, dt, dr)
        r = cal.reports[s]
        assert r.venue.inliers > 0.9 * r.venue.points and r.ground.rms < 0.01


def test_without_a_venue_the_sensors_are_registered_to_each_other(court):
    true = lidar_mcap.read_poses(court)
    cal = calibrate(lidar_mcap.read(court), perturb(true, 4, max_m=0.5, max_deg=3.0), None, n_sweeps=8)
    a, b = (cal.poses[s] for s in sorted(true))
    ta, tb = (true[s] for s in sorted(true))
    rel = lambda p, q: (p.rotation.T @ q.rotation, p.rotation.T @ (q.translation - p.translation))
    (r1, t1), (r2, t2) = rel(a, b), rel(ta, tb)
    assert np.linalg.norm(t1 - t2) < 0.03 and np.degrees(Rotation.from_matrix(r1 @ r2.T).magnitude()) < 0.2
    assert cal.reports[min(true)].pairs  # the registration between them is reported


def test_check_names_the_knocked_sensor_with_the_size_of_its_error(court):
    true = lidar_mcap.read_poses(court)
    knocked = dict(true)
    p = true["os1_south"]
    knocked["os1_south"] = SensorPose(
        "os1_south",
        p.translation + [0.12, -0.05, 0.0],
        Rotation.from_euler("z", 0.8, degrees=True).as_matrix() @ p.rotation,
    )
    rows, _ = check(lidar_mcap.read(court), knocked, load_venue("basketball"), n_sweeps=8)
    by = {r.sensor: r for r in rows}
    assert by["os1_north"].ok and not by["os1_south"].ok
    assert abs(by["os1_south"].translation_cm - 13.0) < 1.5 and abs(by["os1_south"].rotation_deg - 0.8) < 0.05


def test_calibrate_command_writes_the_process_calibration_and_check_exits_1(court, tmp_path):
    true = lidar_mcap.read_poses(court)
    start = tmp_path / "start.yaml"
    start.write_text(
        yaml.safe_dump(
            {
                "sensors": {
                    s: {"translation": p.translation.tolist(), "rotation": p.rotation.tolist()}
                    for s, p in perturb(true, 5).items()
                }
            }
        )
    )
    out = tmp_path / "cal.yaml"
    cli = [
        sys.executable,
        "-m",
        "sportcap.cli",
        "calibrate",
        str(court),
        "--venue",
        "basketball",
        "--sweeps",
        "8",
        "--quiet",
    ]
    r = subprocess.run(
        [*cli, "--calibration", str(start), "--out", str(out)], check=False, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    est = read_calibration(out)
    assert all(_errors(est[s], p)[0] < 3.0 for s, p in true.items())
    assert set(yaml.safe_load(out.read_text())["residuals"]) == set(true) and "os1_north" in r.stdout
    r = subprocess.run([*cli, "--check", str(start)], check=False, capture_output=True, text=True)
    assert (
        r.returncode == 1
        and r.stderr.count("\n") == 1
        and "os1_north is off by" in r.stderr
        and "os1_south is off by" in r.stderr
    )
