"""The background model against what real scenes do: players standing from the first sweep, a
sensor that moves, vegetation and a sloped bank at the zone's edge, a net giving two returns a beam;
and on the real recordings, static scenes give no confirmed track and moving vehicles are reported."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sportcap.detect import Detector, DetectorConfig
from sportcap.detect.background import RangeBackground
from sportcap.detect.ground import GroundGrid
from sportcap.formats.lidar_mcap import LidarMcapWriter
from sportcap.records import Frame, Scan, SensorFrame, SensorPose
from sportcap.venue import load_venue

PERIOD = 100_000_000
RINGS, COLS = 32, 720
_EL = np.radians(np.linspace(-30.0, 5.0, RINGS))
_RING = np.tile(np.arange(RINGS), COLS)
_AZ = -2 * np.pi * np.repeat(np.arange(COLS), RINGS) / COLS
DIRS = np.column_stack([np.cos(_EL[_RING]) * np.cos(_AZ), np.cos(_EL[_RING]) * np.sin(_AZ), np.sin(_EL[_RING])])
BANK = (8.0, np.tan(np.radians(20.0)), 2.0)  # a bank rising from x = 8 m at 20 degrees to a 2 m plateau


def _ground(o, d, bank):
    """Ray parameter of the ground hit: z = 0, or with the bank: the slope and its plateau."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
        if bank is None:
            return t
        x0, k, top = bank
        flat = np.where(o[0] + t * d[:, 0] < x0, t, np.inf)
        ts = (k * (o[0] - x0) - o[2]) / (d[:, 2] - k * d[:, 0])  # z = k (x - x0)
        xs = o[0] + ts * d[:, 0]
        slope = np.where((ts > 0) & (xs >= x0) & (xs <= x0 + top / k), ts, np.inf)
        tp = (top - o[2]) / d[:, 2]
        plateau = np.where((tp > 0) & (o[0] + tp * d[:, 0] > x0 + top / k), tp, np.inf)
    return np.minimum(np.minimum(flat, slope), plateau)


def _box(o, d, lo, hi):
    """Entry and exit ray parameters of an axis-aligned box (inf where missed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
    t0, t1 = np.nanmax(np.minimum(a, b), 1), np.nanmin(np.maximum(a, b), 1)
    hit = t1 >= np.maximum(t0, 0)
    return np.where(hit, np.maximum(t0, 0), np.inf), np.where(hit, t1, np.inf)


def scene(t_ns, origin=(0.0, 0.0, 4.0), yaw=0.0, people=(), walls=(), bank=None, bush=None, net=None, rng=None):
    """One sweep of a 32-beam spinning sensor at `origin`, turned `yaw` rad. people: (x, y)
    0.25 m cylinders 1.8 m tall on the ground; walls: boxes (lo, hi); bush: a box whose beams hit
    a branch half the time, each beam its own at a depth in the box, swaying by 5 cm; net: a box
    every beam through which returns twice (the net and what is behind). Returns (sensor points (N, 3), ring (N,), who (N,):
    person index or -1)."""
    o = np.asarray(origin, float)
    R = Rotation.from_euler("z", yaw).as_matrix()
    d = DIRS @ R.T
    best = _ground(o, d, bank)
    who = np.full(len(d), -1)
    for lo, hi in walls:
        t, _ = _box(o, d, lo, hi)
        best = np.minimum(best, t)
    if bush is not None:
        t0, t1 = _box(o, d, *bush)
        leaf = np.isfinite(t0) & (rng.random(len(d)) < 0.5)
        where = np.random.default_rng(7).random(len(d))  # each beam's branch, the same every sweep
        a, b = np.where(leaf, t0, 0.0), np.where(leaf, t1, 0.0)
        t = np.where(leaf, a + where * (b - a) + rng.uniform(-0.05, 0.05, len(d)), np.inf)
        best = np.minimum(best, t)
    for i, (px, py) in enumerate(people):
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (d[:, 0] * (o[0] - px) + d[:, 1] * (o[1] - py))
        c = (o[0] - px) ** 2 + (o[1] - py) ** 2 - 0.25**2
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
        z = o[2] + t * d[:, 2]
        floor = 0.0 if bank is None else np.clip((px - bank[0]) * bank[1], 0.0, bank[2])
        hit = (disc > 0) & (t > 0) & (z >= floor) & (z <= floor + 1.8) & (t < best)
        best = np.where(hit, t, best)
        who[hit] = i
    keep = np.isfinite(best) & (best < 80)
    pts, ring, who = d[keep] * best[keep, None], _RING[keep], who[keep]
    if net is not None:  # the net's own return, as a dual-return sensor gives it
        t0, _ = _box(o, d, *net)
        front = np.isfinite(t0) & (t0 < best)
        pts = np.concatenate([pts, d[front] * t0[front, None]])
        ring = np.concatenate([ring, _RING[front]])
        who = np.concatenate([who, np.full(front.sum(), -1)])
    return (pts @ R).astype(np.float32), ring.astype(np.uint16), who  # sensor frame: R^T (p)


def frame_of(k, sensor_points, ring, who, origin=(0.0, 0.0, 4.0), yaw=0.0, name="s0"):
    """A one-sensor Frame at slot k; the sensor's pose is the static `origin`, `yaw`."""
    R = Rotation.from_euler("z", yaw).as_matrix()
    t = k * PERIOD
    venue = (sensor_points @ R.T + np.asarray(origin)).astype(np.float32)
    n = len(sensor_points)
    labels = np.column_stack([who, np.full(n, -1)]).astype(np.int16)
    scan = Scan(name, t, venue, sensor_points, ring, np.full(n, t, np.int64), np.ones(n, np.float32), labels)
    return Frame(k, t, (scan,), t + PERIOD // 2)


def near(det, xy, r=0.6):
    return bool(len(det) and (np.linalg.norm(det.position[:, :2] - np.asarray(xy), axis=1) < r).any())


# --- players in view from the first sweep -----------------------------------------------------


def _kickoff(k):
    """Three players standing for the first second, then walking off at 1 m/s."""
    start = [(10.0, 0.0), (-6.0, 8.0), (3.0, -12.0)]
    s = max(0.0, (k - 10) * 0.1)
    return [(x + s * 0.6, y + s * 0.8) for x, y in start]


def test_players_standing_at_the_first_sweep_are_found_from_it_after_the_warm_up():
    frames = [frame_of(k, *scene(k * PERIOD, people=_kickoff(k))) for k in range(30)]
    found = {}
    for warm in (False, True):
        det = Detector(load_venue("football"))
        if warm:
            assert det.warm_up(iter(frames), seconds=3.0) == 30
        found[warm] = [sum(near(det.detect(f).detections, p) for p in _kickoff(f.index)) for f in frames[:10]]
    assert found[True] == [3] * 10, found  # learned over the first seconds: behind each one the floor
    assert sum(found[False]) == 0, found  # the first sweep alone takes them for background


# --- a sensor that moves ----------------------------------------------------------------------

WALLS = [
    ((15.0, -20.0, 0.0), (15.5, 20.0, 3.0)),
    ((-20.0, 12.0, 0.0), (20.0, 12.5, 2.5)),
    ((-12.0, -18.0, 0.0), (-11.0, -10.0, 4.0)),
]


def test_a_sensor_on_a_vehicle_is_judged_moving_and_gives_no_foreground():
    bg = RangeBackground()
    for k in range(6):  # 0.25 m a sweep, as the OS1-128 recording's vehicle
        pts, ring, _ = scene(k * PERIOD, origin=(0.25 * k, 0.0, 2.0), walls=WALLS)
        moving = bg.apply("car", k * PERIOD, pts, ring)
        if k >= 1:  # judged on its first sweep that sees beyond its background
            assert not moving.any()
    j = bg.judgements()["car"]
    assert j["static"] is False and j["moved_at_ns"] == PERIOD and j["max_beyond_share"] > 0.01, j
    assert 0.2 < j["offset_m"] < 0.3, j  # a sweep on, 0.25 m from where it started


def test_a_still_sensor_is_judged_static_and_a_knocked_one_from_the_knock():
    bg = RangeBackground()
    for k in range(40):
        yaw = np.radians(1.5) if k >= 25 else 0.0  # knocked at 2.5 s
        pts, ring, _ = scene(k * PERIOD, yaw=yaw, walls=WALLS, people=[(5.0, -3.0 + 0.15 * k)])
        bg.apply("pole", k * PERIOD, pts, ring)
        if k == 24:
            j = bg.judgements()["pole"]
            assert j["static"] is True and j["max_beyond_share"] < 0.01, j  # the walker leaves no trace beyond
    j = bg.judgements()["pole"]
    assert j["static"] is False and j["moved_at_ns"] == 25 * PERIOD, j
    assert 1.3 < j["offset_deg"] < 1.7, j


def test_a_crowd_stepping_off_its_first_cells_does_not_make_a_still_sensor_moving(monkeypatch):
    # Regression (corner seeds 503, 506, 507, 509, 510, 552, 553): the sensor beside the corner
    # saw the players who stood on its beams in the first sweep step off, and the ground behind
    # them was more than motion_far_share of its returns: it was judged moving at its second
    # sweep and gave no foreground for the rest of the log (player points kept as moving: 0.12
    # instead of 0.97). Its sweep registers where the first lay, so it is still.
    def crowd(k):  # standing in the first sweep; one group steps 0.35 m off at the second, the other at the third
        first = [(3.0 + 0.7 * (i % 3), -5.0 + 0.7 * (i // 3) + (0.35 if k >= 1 else 0.0)) for i in range(24)]
        second = [(-3.0 - 0.7 * (i % 3), -5.0 + 0.7 * (i // 3) + (0.35 if k >= 2 else 0.0)) for i in range(21)]
        return first + second

    import sportcap.detect.background as background

    calls = []
    align = background.small_gicp.align
    monkeypatch.setattr(background.small_gicp, "align", lambda *a, **k: calls.append(1) or align(*a, **k))
    bg = RangeBackground()
    for k in range(6):
        pts, ring, who = scene(k * PERIOD, walls=WALLS, people=crowd(k))
        moving = bg.apply("corner", k * PERIOD, pts, ring)
    j = bg.judgements()["corner"]
    assert j["max_beyond_share"] > bg.motion_far_share, j  # the test can fail: the share alone says moving
    assert j["static"] is True, j
    assert j["offset_m"] < 0.05 and j["offset_deg"] < 0.25, j  # what the registration measured: still
    assert moving[who >= 0].mean() > 0.3  # the players' points off the cells they stood on
    # Registered once: the second group's share (above motion_far_share too) is below the one
    # that registered still.
    assert len(calls) == 1


def test_a_single_sweep_is_not_judged_even_when_replayed_after_a_warm_up():
    bg = RangeBackground()
    sweep = scene(0, walls=WALLS)[:2]
    bg.apply("one", 0, *sweep)
    bg.restart()
    bg.apply("one", 0, *sweep)
    assert bg.judgements()["one"]["static"] is None


# --- vegetation, slopes and nets at the zone's edge -------------------------------------------


def test_vegetation_flickering_at_the_edge_gives_no_detections():
    rng = np.random.default_rng(1)
    bush = ((-14.0, -3.0, 0.0), (-12.5, 3.0, 1.2))
    det = Detector(load_venue("football"))
    walker = lambda k: (6.0, -6.0 + 0.12 * k)
    frames = [frame_of(k, *scene(k * PERIOD, bush=bush, people=[walker(k)], rng=rng)) for k in range(80)]
    det.warm_up(iter(frames[:30]), seconds=3.0)
    in_bush = seen = 0
    for f in frames[30:]:
        d = det.detect(f).detections
        in_bush += int(((d.position[:, 0] < -11.5) & (np.abs(d.position[:, 1]) < 4)).sum())
        seen += near(d, walker(f.index))
    assert in_bush == 0
    assert seen >= 48  # of 50: the walker is still found


def test_players_crossing_a_beam_at_changing_ranges_are_not_taken_for_flicker():
    """On a small court players cross the same beams again and again, each crossing at its own
    range and often seen twice with the floor between (two legs): those beams stay unmasked. A
    beam whose near return keeps coming back at one range (a branch) is masked."""
    pts, ring, _ = scene(0)
    r0 = np.linalg.norm(pts, axis=1)
    az = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    far = (r0 > 14.0) & (r0 < 20.0)
    court, branch = far & (az > 0) & (az < 30), far & (az > 90) & (az < 120)
    assert court.sum() > 20 and branch.sum() > 20
    crossings = [8.0, 8.05, 5.0, 5.05, 11.0, 11.05, 6.5, 6.55, 9.5, 9.55, 4.5, 4.55, 7.2, 7.25]
    bg = RangeBackground()
    for k in range(5):
        bg.apply("s0", k * PERIOD, pts, ring)
    k = 5
    for r in crossings:
        near = pts.copy()
        near[court] *= (r / r0[court])[:, None]
        near[branch] *= (8.0 / r0[branch])[:, None]
        moving = bg.apply("s0", k * PERIOD, near, ring)
        assert moving[court].all(), (k, r)
        bg.apply("s0", (k + 1) * PERIOD, pts, ring)  # the floor between
        k += 2
    assert not moving[branch].any()  # the branch, back at 8 m seven times, is masked


def test_a_sloped_bank_is_ground_and_a_player_on_it_keeps_his_height():
    det = Detector(load_venue("football"))
    on_bank = lambda k: (15.0, -4.0 + 0.15 * k)  # 2 m up the bank
    tops, others = [], 0
    for k in range(40):
        f = frame_of(k, *scene(k * PERIOD, bank=BANK, people=[on_bank(k)]))
        d = det.detect(f).detections
        if k < 10:
            continue
        hit = np.linalg.norm(d.position[:, :2] - on_bank(k), axis=1) < 0.6
        tops += list(d.position[hit, 2])
        others += int((~hit).sum())
    assert not det.ground.flat and others == 0
    # above the bank, not above z = 0 (3.8 m: too tall for a person); the top ring on him is up to
    # 0.3 m below his head at 15 m
    assert len(tops) >= 27 and 1.45 < np.median(tops) < 1.85, tops


def test_a_lone_raised_cell_is_not_ground_but_a_bank_is():
    # Regression (open play seed 500, frame 380): the goalkeeper stood in the goal mouth, where no
    # sensor saw the ground, long enough to be adopted as background; his lowest return, 1.23 m up,
    # raised two lone cells, cutting anyone there at the waist.
    grid = GroundGrid(np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 10.0], [0.0, 10.0]]), cell_m=1.0, raise_m=0.15)
    xy = np.stack(np.meshgrid(np.arange(0.5, 20.0, 0.25), np.arange(0.5, 10.0, 0.25)), -1).reshape(-1, 2)
    keeper = (np.floor(xy[:, 0]) == 3) & (np.floor(xy[:, 1]) == 5)  # all that is seen of cell (3, 5)
    bank = xy[:, 0] >= 16.0  # a 0.6 m bank over the last 4 m
    z = np.where(keeper, 1.23, np.where(bank, 0.6, 0.0))
    grid.learn(np.column_stack([xy, z]))
    assert grid.height(np.array([[3.5, 5.5, 1.5]]))[0] == 0.0
    assert np.allclose(grid.height(np.array([[17.5, 5.5, 2.0], [16.5, 0.5, 2.0]])), 0.6)  # its corner too


def test_a_net_giving_two_returns_a_beam_is_background_and_a_player_behind_it_is_not():
    net = ((-8.0, -6.0, 0.0), (-7.95, 6.0, 3.0))
    wall = [((-15.0, -10.0, 0.0), (-14.5, 10.0, 4.0))]
    bg = RangeBackground()
    counts = []
    for k in range(12):
        people = [(-11.0, 0.0)] if k >= 8 else []
        pts, ring, who = scene(k * PERIOD, walls=wall, net=net, people=people)
        moving = bg.apply("s0", k * PERIOD, pts, ring)
        counts.append(int(moving[who < 0].sum()))
        if k >= 8:
            assert moving[who == 0].mean() > 0.9
    assert sum(counts[2:]) == 0, counts


# --- summary.json -----------------------------------------------------------------------------


def test_process_reports_a_moving_sensor_by_name_and_tracks_nothing_from_it(tmp_path):
    log = tmp_path / "moving.mcap"
    poses = [SensorPose("car", [0, 0, 2.0], np.eye(3)), SensorPose("pole", [0, 0, 4.0], np.eye(3))]
    with LidarMcapWriter(log, poses) as w:
        for k in range(20):
            for name, origin in (("car", (0.25 * k, 0.0, 2.0)), ("pole", (0.0, 0.0, 4.0))):
                pts, ring, _ = scene(k * PERIOD, origin=origin, walls=WALLS, people=[(5.0, 0.2 * k)])
                w.write(
                    SensorFrame(
                        name,
                        k * PERIOD + (3_000_000 if name == "pole" else 0),
                        pts,
                        np.ones(len(pts)),
                        np.zeros(len(pts), np.uint32),
                        ring,
                    )
                )
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "sportcap.cli",
            "process",
            str(log),
            "--out",
            str(tmp_path / "out"),
            "--no-pose",
            "--quiet",
        ],
        check=False,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["sensors"]["car"]["static"] is False and s["sensors"]["pole"]["static"] is True
    assert any(w.startswith("car: the sensor moved") for w in s["warnings"]) and "car: the sensor moved" in r.stderr


# --- the real recordings ----------------------------------------------------------------------

REAL = Path(os.environ.get("SPORTCAP_REAL", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real recordings at {REAL}")


def _run_real(path: Path, tmp_path: Path) -> dict:
    """A real recording calibrated (levelled on its floor) and processed: its summary."""
    import dataclasses

    from sportcap.calibrate import calibrate, write_calibration
    from sportcap.formats import open_log
    from sportcap.pipeline import OutputsConfig, PipelineConfig, process

    source = open_log(path)
    cal = tmp_path / "cal.yaml"
    write_calibration(cal, calibrate(source.read(), source.poses))
    cfg = PipelineConfig.load()
    cfg = dataclasses.replace(
        cfg, outputs=OutputsConfig(rrd=False, result_mcap=False), pose=dataclasses.replace(cfg.pose, enabled=False), detector=DetectorConfig()
    )
    return process(path, tmp_path / "out", cfg, calibration=str(cal), progress=False)


@needs_real
@pytest.mark.parametrize(
    "name",
    [
        "nebula/vlp16_bag",
        "ouster-sdk/OS-0-128-U1_v2.3.0_1024x10.pcap",
        "ouster-sdk/OS-2-128-U1_v2.3.0_1024x10.pcap",
        "ouster-sdk/OS-1-32-G_v2.1.1_1024x10.pcap",
        "ouster-sdk/OS-2-32-U0_v2.0.0_1024x10.pcap",
        "ouster-sdk/OS-0-32-U1_v2.2.0_1024x10.pcap",
        "velodyne/velodyne_vlp16.pcap",
        "velodyne/velodyne_vlp32.pcap",
    ],
)
def test_static_real_scenes_give_no_confirmed_track(name, tmp_path):
    s = _run_real(REAL / name, tmp_path)
    assert s["tracks"] == 0, s
    for j in s["sensors"].values():  # one sweep cannot be judged; more are judged static
        assert j["static"] is (None if j["sweeps_used"] == 1 else True), s["sensors"]


@needs_real
@pytest.mark.parametrize("name", ["ouster-sdk/OS-1-128_v2.3.0_1024x10_lb_n3.pcap", "velodyne/hdl32_example.pcap"])
def test_real_recordings_from_a_moving_vehicle_report_a_moving_sensor(name, tmp_path):
    s = _run_real(REAL / name, tmp_path)
    (j,) = s["sensors"].values()
    assert j["static"] is False and s["tracks"] == 0, s
    assert any("the sensor moved" in w for w in s["warnings"])
