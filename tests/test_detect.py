"""Player detection: background model, grid clustering and splits, rejection, config, and recall /
precision against the simulator's ground truth on short open-play and corner sessions."""

import numpy as np
import pytest

from sportcap.detect import Detector, DetectorConfig, find_players, score_frame
from sportcap.detect.background import RangeBackground, learn_layout
from sportcap.errors import ConfigError
from sportcap.ingest import frames
from sportcap.records import Detections, Frame, Scan
from sportcap.venue import load_venue

RNG = np.random.default_rng(0)


# --- synthetic scenes -------------------------------------------------------------------------

def person(cx: float, cy: float, height: float = 1.8, n: int = 400, rng=RNG) -> np.ndarray:
    """(n, 3) points on a standing body: a 0.18 m torso up to the shoulders, a 0.1 m head above."""
    k = n * 3 // 4
    a = rng.uniform(0, 2 * np.pi, n)
    r = np.where(np.arange(n) < k, 0.18, 0.1)
    z = np.where(np.arange(n) < k, rng.uniform(0.1, height - 0.3, n), rng.uniform(height - 0.25, height, n))
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), z])


def spin_scan(t_ns: int, walls=(), people=(), sensor_z: float = 6.0, rings: int = 32, cols: int = 720,
              name: str = "s0") -> Scan:
    """One sweep of a spinning sensor at (0, 0, sensor_z) over flat ground, with static walls
    (x0, y0, x1, y1, height: a vertical rectangle) and people ((x, y): 0.25 m cylinders, 1.8 m).
    labels[:, 0] is the person index (-1 for ground and walls)."""
    el = np.radians(np.linspace(-35.0, 5.0, rings))
    col = np.repeat(np.arange(cols), rings)
    ring = np.tile(np.arange(rings), cols)
    az = -2 * np.pi * col / cols
    d = np.column_stack([np.cos(el[ring]) * np.cos(az), np.cos(el[ring]) * np.sin(az), np.sin(el[ring])])
    o = np.array([0.0, 0.0, sensor_z])
    best = np.where(d[:, 2] < 0, -sensor_z / np.minimum(d[:, 2], -1e-9), np.inf)
    who = np.full(len(d), -1)
    for x0, y0, x1, y1, h in walls:
        e = np.array([x1 - x0, y1 - y0])
        nrm = np.array([-e[1], e[0]])
        den = d[:, :2] @ nrm
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (np.array([x0, y0]) @ nrm) / den
        p = o + t[:, None] * d
        s = ((p[:, :2] - [x0, y0]) @ e) / (e @ e)
        hit = (t > 0) & (s >= 0) & (s <= 1) & (p[:, 2] >= 0) & (p[:, 2] <= h) & (t < best)
        best = np.where(hit, t, best)
        who[hit] = -1
    for i, (px, py) in enumerate(people):
        dx, dy = d[:, 0], d[:, 1]
        a = dx * dx + dy * dy
        b = -2 * (dx * px + dy * py)
        c = px * px + py * py - 0.25**2
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
        z = sensor_z + t * d[:, 2]
        hit = (disc > 0) & (t > 0) & (z >= 0) & (z <= 1.8) & (t < best)
        best = np.where(hit, t, best)
        who[hit] = i
    keep = np.isfinite(best) & (best < 100)
    sp = (d[keep] * best[keep, None]).astype(np.float32)
    labels = np.column_stack([who[keep], np.full(keep.sum(), -1)]).astype(np.int16)
    return Scan(name, t_ns, sp + o.astype(np.float32), sp, ring[keep].astype(np.uint16),
                np.full(keep.sum(), t_ns, np.int64), np.ones(keep.sum(), np.float32), labels)


def moving_of(bg: RangeBackground, scan: Scan) -> np.ndarray:
    return bg.apply(scan.sensor, scan.stamp_ns, scan.sensor_points, scan.ring)


# --- background model -------------------------------------------------------------------------

def test_layout_is_learned_from_one_sweep():
    s = spin_scan(0, walls=[(20, -30, 20, 30, 3.0)])
    L = learn_layout(s.sensor_points, s.ring)
    assert L.spinning and L.columns == 720 and L.rows == int(s.ring.max()) + 1  # top rings saw only sky
    assert np.abs(L.phase).max() < 1e-4


def test_static_wall_is_background_and_a_walker_is_not():
    bg = RangeBackground()
    wall = (20, -30, 20, 30, 3.0)
    sizes = None
    for k in range(30):  # 3 s at 10 Hz; the walker crosses in front of the wall at 1.5 m/s
        s = spin_scan(k * 100_000_000, walls=[wall], people=[(12.0, -2.0 + 0.15 * k)])
        m = moving_of(bg, s)
        body = s.labels[:, 0] == 0
        if k == 0:
            sizes = bg.background(s.sensor).shape
            continue
        assert not m[~body].any(), f"sweep {k}: wall or ground kept as moving"
        if k >= 5:  # the first sweep learned him as background where he stood, until he left that spot
            assert m[body].mean() > 0.9, f"sweep {k}: walker recall {m[body].mean():.2f}"
    assert bg.background(s.sensor).shape == sizes  # memory constant


def test_new_static_object_is_adopted_and_sky_is_far():
    bg = RangeBackground(adopt_s=1.0, sky_s=0.5)
    wall = (15, -5, 15, 5, 2.0)
    counts = []
    for k in range(30):
        s = spin_scan(k * 100_000_000, walls=[wall] if k >= 5 else [])
        counts.append(int(moving_of(bg, s).sum()))
    assert counts[0] == 0 and all(c == 0 for c in counts[1:5])
    assert counts[6] > 50  # a newly placed object is moving at first ...
    assert all(c == 0 for c in counts[17:]), counts  # ... and background after adopt_s (10 sweeps)


def test_a_tracked_player_standing_still_is_not_adopted():
    # A player walks in and stands still for three times adopt_s. Untracked, his cells take his
    # range and he fades into the background; where the tracker expects him (within hold_m)
    # they do not. Something put down away from him is adopted all the same.
    def still(tracked):
        bg = RangeBackground(adopt_s=1.0)
        out = []
        for k in range(45):
            xy = (8.0, -3.0 + 0.3 * min(k, 10))
            s = spin_scan(k * 100_000_000, walls=[(15, -5, 15, 5, 2.0)] if k >= 5 else [], people=[xy])
            m = bg.apply(s.sensor, s.stamp_ns, s.sensor_points, s.ring, s.points,
                         np.array([xy]) + 0.05 if tracked else None)
            body = s.labels[:, 0] == 0
            out.append((m[body].mean(), int(m[~body].sum())))
        return out

    held, faded = still(True), still(False)
    assert all(share > 0.9 for share, _ in held[40:]), held[40:]
    assert all(share == 0 for share, _ in faded[35:]), faded[35:]
    assert held[8][1] > 50 and held[44][1] == 0  # the wall, put down at 0.5 s, is adopted all the same


def still_player_tracks(frames: int, **config) -> list[tuple[int, str]]:
    """The tracks reported at the end of a player walking in and standing still from 1 s on,
    detected with the tracker's predictions (background_adopt_s 1 s and `config`)."""
    from sportcap.track import Tracker

    det = Detector(load_venue("football"), DetectorConfig(background_adopt_s=1.0, **config))
    tracker, out = Tracker(), []
    for k in range(frames):
        t = k * 100_000_000
        s = spin_scan(t, people=[(8.0, -3.0 + 0.3 * min(k, 10))])
        predicted = tracker.predict(t)[1] if k else None
        out = tracker.update(det.detect(Frame(k, t, (s,), t), predicted).detections)
    return [(tr.track_id, tr.state) for tr in out]


def test_a_player_standing_still_stays_tracked():
    # The detector hands the tracker's predictions to the background: a player who walks in and
    # stands still for four times adopt_s keeps his track; without the hold he fades out.
    assert still_player_tracks(50, background_hold_m=0.6) == [(1, "confirmed")]
    assert still_player_tracks(50, background_hold_m=0.0) == []


def test_the_hold_on_a_tracked_still_object_ends():
    # A player-sized object carried in and put down (a training mannequin) is tracked, so the
    # hold kept it foreground, and a track, for good. The hold lasts background_hold_max_s past
    # background_adopt_s: then the object is adopted and its track ends.
    assert still_player_tracks(80, background_hold_max_s=2.0) == []  # adopted from 1 + 1 + 2 s: gone by 8 s
    assert still_player_tracks(80, background_hold_max_s=10.0) == [(1, "confirmed")]


def test_player_against_the_sky_is_moving():
    bg = RangeBackground(sky_s=0.5)
    for k in range(8):  # beams near and above the horizon never return: an infinite background
        moving_of(bg, spin_scan(k * 100_000_000, sensor_z=1.0))
    rows = bg.background("s0").shape[0]
    s = spin_scan(800_000_000, people=[(5.0, 0.0)], sensor_z=1.0)
    body = s.labels[:, 0] == 0
    assert (body & (s.ring >= rows)).sum() > 10  # rings that never returned before
    m = moving_of(bg, s)
    assert m[body & (s.points[:, 2] > 0.3)].all()  # lower, the grass behind the feet is within the margin


def test_cells_numbered_in_the_drivers_order_change_nothing():
    # The same sweeps listed firing by firing (the simulator, Velodyne) and ring by ring (ouster-ros):
    # the image is numbered column by column for the first and row by row for the second, and both
    # see the same moving returns and learn the same background, through the rows added when rings
    # that never returned start to (the player against the sky).
    bgs = {True: RangeBackground(sky_s=0.5), False: RangeBackground(sky_s=0.5)}
    rows = []
    for k in range(10):
        s = spin_scan(k * 100_000_000, people=[(5.0, 0.3 * k)] if k >= 8 else [], walls=[(12, -5, 12, 5, 2.0)],
                      sensor_z=1.0)
        by_ring = np.lexsort((np.arange(len(s.ring)), s.ring))  # ring by ring, each in firing order
        firing = moving_of(bgs[True], s)
        rowwise = bgs[False].apply(s.sensor, s.stamp_ns, s.sensor_points[by_ring], s.ring[by_ring])
        assert np.array_equal(firing[by_ring], rowwise), f"sweep {k}"
        rows.append(bgs[True].layout("s0").rows)
        if k >= 8:
            assert firing[s.labels[:, 0] == 0].sum() > 10
    assert bgs[True].layout("s0").by_column and not bgs[False].layout("s0").by_column
    assert rows[-1] > rows[0] == rows[7]  # the top ring came with the player, at sweep 8
    assert np.array_equal(bgs[True].background("s0"), bgs[False].background("s0"))
    assert np.array_equal(bgs[True].flickering("s0"), bgs[False].flickering("s0"))


def test_missing_returns_are_ignored():
    bg = RangeBackground()
    for k in range(4):
        s = spin_scan(k * 100_000_000, people=[(10.0, 0.5 * k)])
        sp = s.sensor_points.copy()
        sp[::7] = 0.0  # how drivers mark missing returns
        sp[3::7] = np.nan
        m = bg.apply(s.sensor, s.stamp_ns, sp, s.ring)
        assert not m[::7].any() and not m[3::7].any()
    assert bg.layout("s0").spinning and np.isfinite(bg.background("s0")).any()
    assert not np.isnan(bg.background("s0")).any()


def test_standing_player_at_start_is_found_once_he_moves():
    bg = RangeBackground()
    for k in range(12):
        y = 0.0 if k < 5 else 0.2 * (k - 4)  # standing, then walking across the sensor's view
        s = spin_scan(k * 100_000_000, people=[(10.0, y)])
        m = moving_of(bg, s)
    assert m[(s.labels[:, 0] == 0) & (s.points[:, 2] > 0.3)].all()


# --- clustering, splits and rejection ---------------------------------------------------------

def test_two_players_half_a_metre_apart_split_by_head_peaks():
    pts = np.concatenate([person(0.0, 0.0), person(0.5, 0.0)])
    out = find_players(pts, DetectorConfig())
    d = out.detections
    assert len(d.n_points) == 2
    x = np.sort(d.position[:, 0])
    assert abs(x[0]) < 0.12 and abs(x[1] - 0.5) < 0.12
    assert np.allclose(d.position[:, 2], 1.8, atol=0.05)
    for a in (d.position, d.size, d.confidence):
        assert np.isfinite(a).all()
    assert (d.confidence > 0.5).all() and (d.confidence <= 1).all()
    assert len(out.point_cluster) == len(pts) and (out.point_cluster >= 0).all()
    # without the split they are one (wide) cluster
    assert len(find_players(pts, DetectorConfig(peak_split=False)).detections.n_points) == 1


def test_a_detection_reports_its_kit_and_its_head():
    # Two team-mates in one kit (intensity 190 below the head) with different skin (head 100 and
    # 140): the whole cluster's median is the kit's, the head band's the skin's; a head of fewer
    # than head_min_points points in the band is unknown.
    a, b = person(0.0, 0.0), person(3.0, 0.0)
    pts = np.concatenate([a, b])
    head = pts[:, 2] >= 1.8 - 0.15
    intensity = np.where(head, np.where(pts[:, 0] < 1.5, 100.0, 140.0), 190.0)
    d = find_players(pts, DetectorConfig(), intensity=intensity).detections
    order = np.argsort(d.position[:, 0])
    assert np.allclose(d.intensity[order], 190.0) and np.allclose(d.head_intensity[order], [100.0, 140.0])
    sparse = np.concatenate([a[a[:, 2] < 1.5], a[a[:, 2] >= 1.8 - 0.15][:4]])  # the torso and four head points
    d = find_players(sparse, DetectorConfig(), intensity=np.full(len(sparse), 50.0)).detections
    assert len(d) == 1 and np.isnan(d.head_intensity[0]) and d.intensity[0] == 50.0
    assert np.isnan(find_players(pts, DetectorConfig()).detections.head_intensity).all()  # no intensity: unknown


def test_two_players_linked_by_their_arms_split_at_the_gap_between_them():
    # Regression (corner seed 504, first frames): two players 0.8-0.95 m apart, arms up towards
    # each other at shoulder height, their cells linked into one cluster. Beside each head the
    # corridor between them held arms a few cm below it, too shallow a dip, and its empty middle
    # was no evidence: born one track, they traded ids when they parted. A sensor that sees each
    # head with peak_gap_points points and nothing over peak_gap_m between them sees two bodies.
    rng = np.random.default_rng(1)

    def braced(cx, toward):
        arm = np.stack(np.meshgrid(np.linspace(0.1, 0.2, 6), np.linspace(-0.05, 0.05, 4), np.linspace(1.62, 1.7, 3)), -1)
        arm = arm.reshape(-1, 3) * [toward, 1, 1] + [cx, 0, 0]
        return np.concatenate([person(cx, 0.0, rng=rng), arm])

    for _ in range(5):
        pts = np.concatenate([braced(0.0, 1), braced(0.8, -1)])
        d = find_players(pts, DetectorConfig()).detections
        assert len(d.n_points) == 2 and np.allclose(np.sort(d.position[:, 0]), [0.0, 0.8], atol=0.05)
        assert len(find_players(pts, DetectorConfig(peak_gap_m=10.0)).detections.n_points) == 1  # can fail
    # a far player is two scan lines 0.4 m apart, a few points each, with nothing between: one
    lines = [np.column_stack([np.full(6, x), np.zeros(6), np.linspace(0.2, top, 6)]) for x, top in ((0.0, 1.75), (0.4, 1.7))]
    assert len(find_players(np.concatenate(lines), DetectorConfig()).detections.n_points) == 1


def test_raised_arm_is_not_a_second_player():
    t = RNG.uniform(0, 1, 150)
    arm = np.column_stack([0.2 + 0.3 * t, RNG.normal(0, 0.03, 150), 1.45 + 0.7 * t])  # hand 2.15 m, 0.5 m out
    d = find_players(np.concatenate([person(0.0, 0.0), arm]), DetectorConfig()).detections
    assert len(d.n_points) == 1 and abs(d.position[0, 2] - 2.15) < 0.05


def test_a_huge_blob_bounds_the_head_peak_search(monkeypatch):
    """Regression: a vegetated slope at the zone's edge (one component of thousands of points and
    hundreds of height peaks) took 0.5-3.4 s a frame in the pairwise head search. A frame now
    evaluates at most split_max_pairs pairs, the smallest components first: players beside the
    blob are still split when the blob is left unsplit."""
    import sportcap.detect.cluster as cluster_module

    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 3, (10_000, 2))  # 49 head-like domes on a 0.45 m grid over shrubs 0.8 m high
    blob = np.column_stack([xy, np.maximum(0.8, 1.6 - 20.0 * (((xy + 0.225) % 0.45 - 0.225) ** 2).sum(1))])
    pts = np.concatenate([blob + rng.normal(0, 0.01, blob.shape), person(10.0, 10.0), person(10.5, 10.0)])
    calls = []
    dip = cluster_module.head_dip
    monkeypatch.setattr(cluster_module, "head_dip", lambda *a: calls.append(1) or dip(*a))
    for cfg in (DetectorConfig(), DetectorConfig(split_max_pairs=1)):
        counts, calls[:] = {}, []
        d = find_players(pts, cfg, counts=counts).detections
        assert len(calls) == counts["split_pairs"] <= cfg.split_max_pairs, (len(calls), counts)
        beside = np.linalg.norm(d.position[:, :2] - [10.25, 10.0], axis=1) < 1.0
        assert beside.sum() == 2  # the two players half a metre apart
    assert counts == {"split_pairs": 1, "split_unsearched": 1}  # the blob left unsplit
    counts = {}  # the search unbounded, as it was
    find_players(blob, DetectorConfig(split_max_peaks=10**6, split_max_pairs=10**9, split_max_pair_m=1e9), counts=counts)
    assert counts["split_pairs"] > 5 * DetectorConfig().split_max_pairs


def test_tracker_predictions_split_what_geometry_cannot():
    pts = np.concatenate([person(0.0, 0.0), person(0.28, 0.0)])  # heads too close to be two peaks
    # 0.64 m across, the pair is below the default predicted_min_extent_m (one body's width plus
    # margin), so the rule is off here; the next test holds it.
    cfg = DetectorConfig(predicted_min_extent_m=0.0)
    assert len(find_players(pts, cfg).detections.n_points) == 1
    d = find_players(pts, cfg, predicted=np.array([[0.0, 0.05], [0.3, -0.05], [20.0, 0.0]])).detections
    assert len(d.n_points) == 2
    assert np.allclose(np.sort(d.position[:, 0]), [0.0, 0.28], atol=0.12)


def test_predictions_split_off_a_player_hidden_behind_his_partner():
    # The sensors see the marker's back and, over his shoulder, 12 points of the attacker's upper
    # body: under a fifth of the cluster and no legs, which the head-peak rules would drop.
    front = person(0.0, 0.0, n=300)
    rng = np.random.default_rng(3)
    behind = np.column_stack([0.5 + rng.normal(0, 0.05, 12), rng.normal(0, 0.08, 12), rng.uniform(0.9, 1.8, 12)])
    pts = np.concatenate([front, behind])
    cfg = DetectorConfig()
    pred = np.array([[0.0, 0.0], [0.5, 0.0]])
    d = find_players(pts, cfg, predicted=pred).detections
    assert len(d.n_points) == 2
    assert np.allclose(np.sort(d.position[:, 0]), [0.0, 0.5], atol=0.1)
    assert sorted(d.n_points.tolist()) == [12, 300]
    # With the head-peak rules for its parts, the hidden player stays merged.
    strict = DetectorConfig(predicted_part_min_points=int(0.2 * len(pts)) + 1, predicted_part_max_bottom_m=0.5)
    assert len(find_players(pts, strict, predicted=pred).detections.n_points) == 1
    # Two tracks on one player (0.36 m across) do not split him between them.
    assert len(find_players(front, cfg, predicted=np.array([[-0.1, 0.0], [0.3, 0.0]])).detections.n_points) == 1
    assert len(find_players(front, DetectorConfig(predicted_min_extent_m=0.0),
                            predicted=np.array([[-0.1, 0.0], [0.3, 0.0]])).detections.n_points) == 2
    # Time stamps: each detection's mean point time.
    t = np.concatenate([np.full(300, 1_000), np.full(12, 2_000)]).astype(np.int64)
    d = find_players(pts, cfg, predicted=pred, time_ns=t, stamp_ns=1_500).detections
    assert d.stamp_ns == 1_500 and sorted(d.time_ns.tolist()) == [1_000, 2_000]


def test_a_split_among_lagging_predictions_finds_both_bodies():
    # Regression (basketball seed 501, 49.4 s): two players in contact, the tracks' predictions
    # 0.2 m behind them. Cut halfway between the predictions, the front player's part took the
    # back half of the other, its detection moved onto him, the next prediction lagged more, and
    # the tracks traded players. The seeds now move to the centres of the upper bodies (k-means on
    # the points above predicted_refine_min_z_m) before the cut.
    rng = np.random.default_rng(7)
    pts = np.concatenate([person(0.0, 0.0, rng=rng), person(0.45, 0.0, rng=rng)])
    pred = np.array([[-0.2, 0.0], [0.25, 0.0]])
    cfg = DetectorConfig()
    assert cfg.predicted_refine > 0
    d = find_players(pts, cfg, predicted=pred).detections
    assert np.allclose(np.sort(d.position[:, 0]), [0.0, 0.45], atol=0.03)
    assert sorted(d.n_points.tolist()) == [400, 400]
    plain = find_players(pts, DetectorConfig(predicted_refine=0), predicted=pred).detections
    assert np.sort(plain.position[:, 0])[1] < 0.38  # the old cut: the second part holds half the first body


def test_lloyd_moves_seeds_to_their_points_centres():
    from sportcap.detect.cluster import lloyd

    xy = np.array([[0.0, 0.0], [0.2, 0.0], [1.0, 0.0], [1.2, 0.0], [5.0, 5.0]])
    use = np.array([True, True, True, True, False])  # the far point is below the upper body
    seeds = np.array([[0.4, 0.0], [0.8, 0.0], [9.0, 9.0]])
    assert np.allclose(lloyd(xy, use, seeds, 10), [[0.1, 0.0], [1.1, 0.0], [9.0, 9.0]])  # the third has none
    assert np.allclose(lloyd(xy, use, seeds, 0), seeds)
    assert np.allclose(lloyd(xy, np.zeros(5, bool), seeds, 10), seeds)
    one = lloyd(xy, use, np.array([[-1.0, 0.0], [0.1, 0.0]]), 1)  # one step: the near seed takes all four
    assert np.allclose(one, [[-1.0, 0.0], [0.6, 0.0]])


def test_predictions_overrule_a_peak_split_that_cuts_off_an_arm():
    # Regression (corner seed 101, frame 368): a tall player holds a hand out and up on one side,
    # with a leg stepping out under it, and a partner stands hidden behind his other shoulder. The
    # hand passes for a second head: the head-peak split gives a body (with the partner) and an
    # arm. The two tracks there know better.
    rng = np.random.default_rng(5)
    t = rng.uniform(0, 1, 20)
    arm = np.column_stack([-0.2 - 0.3 * t, rng.normal(0, 0.03, 20), 1.25 + rng.normal(0, 0.02, 20)])
    hand = np.column_stack([-0.65 + rng.normal(0, 0.03, 8), rng.normal(0, 0.03, 8), rng.uniform(1.4, 1.6, 8)])
    leg = np.column_stack([-0.45 + rng.normal(0, 0.03, 20), rng.normal(0, 0.05, 20), rng.uniform(0.05, 0.8, 20)])
    behind = np.column_stack([0.5 + rng.normal(0, 0.05, 12), rng.normal(0, 0.08, 12), rng.uniform(0.9, 1.75, 12)])
    pts = np.concatenate([person(0.0, 0.0, 1.85, n=120, rng=rng), arm, hand, leg, behind])
    cfg = DetectorConfig()
    alone = find_players(pts, cfg).detections
    assert np.allclose(np.sort(alone.position[:, 0]), [-0.48, 0.02], atol=0.05)  # an arm and a body
    d = find_players(pts, cfg, predicted=np.array([[0.0, 0.0], [0.5, 0.0]])).detections
    assert len(d.n_points) == 2 and np.allclose(np.sort(d.position[:, 0]), [-0.1, 0.5], atol=0.05)
    assert sorted(d.n_points.tolist()) == [12, len(pts) - 12]
    # Where peaks and predictions agree, the predictions give the same two players.
    pair = np.concatenate([person(0.0, 0.0, rng=rng), person(0.5, 0.0, rng=rng)])
    both = find_players(pair, cfg, predicted=np.array([[0.0, 0.0], [0.5, 0.0]])).detections
    assert np.allclose(np.sort(both.position[:, 0]), [0.0, 0.5], atol=0.12)


def test_a_keeper_seen_by_two_points_is_a_low_confidence_detection():
    # Regression (corner seeds 101-104): a keeper in his goal, below the near sensor's view, shows
    # 2-6 points; at two he was dropped. Two points only extend a track (below high_thresh). A far
    # player of a sparse rig (four VLP-16, configs/pipeline/sparse.yaml) shows 1-4: there one point
    # is a detection too, of low confidence.
    from sportcap.pipeline import PipelineConfig

    pts = np.array([[52.9, 3.1, 1.2], [52.95, 3.15, 1.45]])
    d = find_players(pts, DetectorConfig()).detections
    assert len(d.n_points) == 1 and d.n_points[0] == 2 and 0.1 < d.confidence[0] < 0.5
    assert len(find_players(pts[:1], DetectorConfig()).detections) == 0
    sparse = PipelineConfig.load("sparse")
    d = find_players(pts, sparse.detector).detections
    assert len(d.n_points) == 1 and sparse.tracker.high_thresh < d.confidence[0] < 0.7
    one = find_players(pts[:1], sparse.detector).detections
    assert len(one.n_points) == 1 and one.confidence[0] < min(0.4, d.confidence[0])


def test_far_player_in_a_few_scan_lines_is_one_detection():
    lines = [np.column_stack([np.full(5, 0.3 * i), np.zeros(5), np.linspace(0.2, 1.75, 5)]) for i in range(3)]
    d = find_players(np.concatenate(lines), DetectorConfig()).detections
    assert len(d.n_points) == 1 and d.n_points[0] == 15


def test_goal_post_and_crossbar_are_rejected():
    z = np.arange(0.1, 2.5, 0.02)
    post = np.column_stack([RNG.normal(0, 0.02, len(z)), RNG.normal(5, 0.02, len(z)), z])
    y = np.arange(-3.66, 3.66, 0.03)
    bar = np.column_stack([RNG.normal(10, 0.03, len(y)), y, RNG.normal(2.45, 0.03, len(y))])
    out = find_players(np.concatenate([post, bar]), DetectorConfig())
    assert len(out.detections.n_points) == 0 and (out.point_cluster == -1).all()


def test_a_sensor_without_intensity_leaves_the_looks_to_the_others():
    # A mixed rig: sensor s1's driver reports no intensity (all zeros). Its points are unknown,
    # not dark: the detection's kit and head medians are s0's. Before, most of the cluster's
    # points were s1's zeros and its medians were 0.
    import dataclasses

    det = Detector(load_venue("football"), DetectorConfig(head_min_points=2))  # s0 sees a small head
    for k in range(12):
        t = k * 100_000_000
        s1 = spin_scan(t, people=[(8.0, -3.0 + 0.3 * k)], name="s1")
        s1 = dataclasses.replace(s1, intensity=np.zeros(len(s1.points), np.float32))
        every = slice(None, None, 2)  # s0 sees half as many points: zeros are most of them
        s0 = Scan("s0", t, s1.points[every], s1.sensor_points[every], s1.ring[every], s1.time_ns[every],
                  np.full(len(s1.points[every]), 100.0, np.float32), s1.labels[every])
        d = det.detect(Frame(k, t, (s0, s1), t)).detections
    assert len(d) == 1 and d.intensity[0] == 100.0 and d.head_intensity[0] == 100.0
    alone = dataclasses.replace(s1, stamp_ns=t + 100_000_000)
    d = det.detect(Frame(12, t + 100_000_000, (alone,), t + 100_000_000)).detections
    assert len(d) == 1 and np.isnan(d.intensity[0]) and np.isnan(d.head_intensity[0])  # nothing known


def test_empty_frame():
    det = Detector(load_venue("football"))
    for scans in ((), (spin_scan(0),)):
        out = det.detect(Frame(0, 0, scans, 0))
        assert isinstance(out.detections, Detections)
        assert out.detections.position.shape == (0, 3) and out.detections.size.shape == (0, 3)
        assert len(out.detections.n_points) == 0 and len(out.detections.time_ns) == 0
        assert out.moving_points.shape == (0, 3) and out.stats["detections"] == 0
    out = find_players(np.zeros((0, 3)), DetectorConfig())
    assert out.detections.position.shape == (0, 3) and out.clusters == 0


# --- config -----------------------------------------------------------------------------------

def test_bad_config_keys_fail_naming_the_key():
    from sportcap.pipeline import PipelineConfig

    assert PipelineConfig.from_overrides({"detector": {"min_points": 5, "link_m": 1}}).detector.link_m == 1.0
    cases = [
        ({"min_point": 5}, "x.yaml: detector: unknown key 'min_point' (did you mean 'min_points'?)"),
        ({"min_points": 2.5}, "x.yaml: detector.min_points: expected an integer"),
        ({"cell_m": "a"}, "x.yaml: detector.cell_m: expected a number"),
        ({"peak_split": 1}, "x.yaml: detector.peak_split: expected true or false"),
        ({"cell_m": -1.0}, "x.yaml: detector.cell_m: expected a number in [0.01, 1]"),
        ({"z_min_m": 3.0}, "x.yaml: detector: z_max_m: must be above z_min_m"),
        ({"background_hold_m": -0.5}, "x.yaml: detector.background_hold_m: expected a number in [0, "),
        ({"head_min_points": 0}, "x.yaml: detector.head_min_points: expected an integer in [1, "),
    ]
    for d, msg in cases:
        with pytest.raises(ConfigError) as e:
            PipelineConfig.from_overrides({"detector": d}, "x.yaml")
        assert str(e.value).startswith(msg) and "\n" not in str(e.value), str(e.value)
    with pytest.raises(ConfigError, match="detector.cell_m"):  # settings built in code are checked too
        DetectorConfig(cell_m=-1.0)


# --- simulated sessions -----------------------------------------------------------------------

WARMUP = 10  # frames; the background is learned after one sweep, players standing still then move
# open play starts from its kick-off formation, held for up to 2 s: standing in view from the first
# sweep, the players are background until they have moved (sportcap/detect/background.py)
KICKOFF_WARMUP = 30


def _simulate(tmp_path_factory, name, **kw):
    from sportcap.sim.session import SimConfig, simulate

    out = tmp_path_factory.mktemp(name)
    simulate(SimConfig(**kw), out, progress=False)
    return out


def _score(session, configs, warmup=WARMUP):
    """Per config: detection (tp, fp, fn) and point recall / background fraction after warm-up."""
    gt = np.load(session / "gt.npz")
    pel, stamps = gt["joints"][:, :, 0, :2].astype(np.float64), gt["timestamps_ns"]
    venue = load_venue("football")
    dets = [Detector(venue, c) for c in configs]
    tot = np.zeros((len(configs), 3), int)
    pts = np.zeros((len(configs), 3), int)  # player points kept, player points, background kept
    for f in frames(session / "session.mcap"):
        outs = [d.detect(f) for d in dets]
        if f.index < warmup or len(f.scans) < 4:  # the last, partial frame has fewer sweeps
            continue
        lab = np.concatenate([s.labels[:, 0] for s in f.scans])
        for i, out in enumerate(outs):
            sc = score_frame(out, pel, stamps)
            assert sc.matched.sum() == sc.tp and not (sc.matched & ~sc.present).any()
            tot[i] += sc[:3]
            ml = lab[out.moving_index]
            pts[i] += [(ml >= 0).sum(), (lab >= 0).sum(), (ml < 0).sum()]
    return tot, pts


@pytest.fixture(scope="module")
def open_play(tmp_path_factory):
    return _simulate(tmp_path_factory, "open", players=22, duration_s=5.0, seed=3, scenario="open")


@pytest.fixture(scope="module")
def corner(tmp_path_factory):
    return _simulate(tmp_path_factory, "corner", players=12, duration_s=4.0, seed=4, scenario="corner")


def test_open_play_recall_and_precision(open_play):
    (tp, fp, fn), (kept, player, bg) = (a[0] for a in _score(open_play, [DetectorConfig()], KICKOFF_WARMUP))
    assert kept / player >= 0.9, f"point recall {kept / player:.3f}"
    assert bg / (kept + bg) < 0.01, f"background share of moving points {bg / (kept + bg):.4f}"
    assert tp + fn >= 22 * 15
    assert tp / (tp + fn) >= 0.97 and tp / (tp + fp) >= 0.97, (tp, fp, fn)


def test_corner_head_peak_split_keeps_players_in_contact_apart(corner):
    tot, _ = _score(corner, [DetectorConfig(), DetectorConfig(peak_split=False)])
    recall = tot[:, 0] / (tot[:, 0] + tot[:, 2])
    assert recall[0] >= 0.9, tot
    assert recall[1] < recall[0] - 0.05, recall
    assert tot[0, 0] / (tot[0, 0] + tot[0, 1]) >= 0.9, tot
