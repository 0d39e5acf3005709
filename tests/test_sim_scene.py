"""LiDAR simulator scene: venue meshes, sensor patterns and rigs, config errors, exact ray casting."""

import numpy as np
import pytest
import torch

from sportcap.config import ConfigError
from sportcap.sim.raycast import Raycaster
from sportcap.sim.sensors import load_rig, presets, rotation_from_ypr, scan_pattern
from sportcap.venue import load_venue

RIGS = ("football-4x-os1-128", "football-8x-os1-128", "football-4x-vlp16", "football-livox",
        "basketball-2x-os1-64")


def rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.fixture(scope="module")
def standing(body):
    """(3, V, 3) bodies, z up, feet on z = 0, facing -y: arms down with slightly bent elbows, then two
    with a little pose noise."""
    torch.set_num_threads(1)
    pose = torch.zeros(3, 69)
    pose[:, 45 + 2], pose[:, 48 + 2] = -1.2, 1.2  # shoulders (joints 16, 17): arms down
    pose[:, 51 + 1], pose[:, 54 + 1] = -0.4, 0.4  # elbows (18, 19): slightly bent
    pose[1:] += 0.2 * torch.randn(2, 69, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        v = body(global_orient=torch.tensor([[np.pi / 2, 0, 0]] * 3), body_pose=pose).vertices.double().numpy()
    return v - np.array([0, 0, 1.0]) * v[..., 2].min(axis=1)[:, None, None]


@pytest.fixture(scope="module")
def faces(body):
    return body.faces.numpy()


@pytest.fixture(scope="module")
def football():
    return load_venue("football")


def place(v: np.ndarray, xy, yaw: float) -> np.ndarray:
    """Body vertices (V, 3) turned by yaw about z (yaw 0 faces -y) and moved to ground point xy."""
    return (v @ rz(yaw).T + np.array([xy[0], xy[1], 0.0])).astype(np.float32)


def moller_trumbore(o: np.ndarray, d: np.ndarray, tri: np.ndarray):
    """float64 nearest hit of rays o, d (N, 3) over all triangles (T, 3, 3): t (N,) inf if none, index (N,)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    t_best, i_best = np.full(len(d), np.inf), np.full(len(d), -1)
    for s in range(0, len(d), 8):
        dd, oo = d[s:s + 8, None], o[s:s + 8, None]
        p = np.cross(dd, e2)
        det = np.einsum("rtk,tk->rt", p, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = oo - tri[None, :, 0]
            u = np.einsum("rtk,rtk->rt", tv, p) * inv
            q = np.cross(tv, e1)
            v = np.einsum("rk,rtk->rt", d[s:s + 8], q) * inv
            t = np.einsum("tk,rtk->rt", e2, q) * inv
        ok = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        t_best[s:s + 8], i_best[s:s + 8] = t.min(1), np.where(np.isfinite(t.min(1)), t.argmin(1), -1)
    return t_best, i_best


# --- venues --------------------------------------------------------------------------------------

def test_venues_meshes_and_materials(football):
    basket = load_venue("basketball")
    for v in (football, basket):
        assert v.vertices.dtype == np.float32 and v.faces.dtype == np.int32 and v.face_material.dtype == np.int8
        assert v.faces.max() < len(v.vertices) and len(v.face_material) == len(v.faces)
        assert len(v.reflectivity) == len(v.materials) and ((0 <= v.reflectivity) & (v.reflectivity <= 1)).all()
        assert set(np.unique(v.face_material)) == set(range(len(v.materials)))  # every material is used
        hx, hy = v.field_length_m / 2, v.field_width_m / 2
        zx, zy = np.abs(v.activity_zone).max(0)
        assert zx > hx and zy > hy
    assert (football.field_length_m, football.field_width_m) == (105, 68)
    assert (basket.field_length_m, basket.field_width_m) == (28, 15)
    goal = football.vertices[football.faces[football.face_material == football.materials.index("goal")]]
    assert goal[..., 2].max() == pytest.approx(2.44 + 0.12, abs=1e-5)  # crossbar top
    assert np.abs(goal[..., 0]).min() == pytest.approx(52.5 - 0.06, abs=1e-4)  # posts on the goal line
    hoop = basket.vertices[basket.faces[basket.face_material == basket.materials.index("hoop")]]
    assert hoop[..., 2].max() == pytest.approx(3.05, abs=0.02)
    walls = basket.vertices[basket.faces[basket.face_material == basket.materials.index("wall")]]
    assert walls[..., 2].max() == pytest.approx(6.0) and np.abs(walls[..., 0]).max() == pytest.approx(19.0)


def test_static_hits(football, faces):
    rc = Raycaster(football, faces, max_bodies=2, device="cpu")
    # straight down onto the grass, and along the goal line at crossbar height into the crossbar
    o = np.array([[0, 0, 6.0], [52.5, -20, 2.5]])
    d = np.array([[0, 0, -1.0], [0, 1, 0.0]])
    h = rc.cast(o, d, 120.0)
    assert h.body.tolist() == [-1, -1]
    mats = [football.materials[football.face_material[f]] for f in h.face]
    assert mats == ["ground", "goal"]
    assert h.distance[0] == pytest.approx(6.0, abs=1e-5) and h.cos_incidence[0] == pytest.approx(1.0)
    assert h.distance[1] == pytest.approx(20 - 3.66 - 0.12, abs=0.01)  # near side of the near post
    up = rc.cast(np.array([0, 0, 6.0]), np.array([[0, 0, 1.0], [0, 0, -1.0]]), 5.0)  # sky; ground too far
    assert up.body.tolist() == [-2, -2] and np.isinf(up.distance).all() and up.face.tolist() == [-1, -1]
    assert (up.bary == 0).all() and (up.cos_incidence == 0).all()


# --- exact casting -------------------------------------------------------------------------------

def test_warp_matches_float64_reference(football, standing, faces):
    bodies = np.stack([place(standing[0], (45, 0), 0.3), place(standing[1], (47.5, 2.0), 2.0),
                       place(standing[2], (50.5, -1.5), -1.0)])
    rc = Raycaster(football, faces, max_bodies=4, device="cpu")
    rc.set_bodies(bodies)
    rng = np.random.default_rng(0)
    origin = np.array([30.0, 6.0, 6.0])
    # aim inside random body triangles, around the goal and at the sky (never at vertices)
    f = rng.integers(0, len(faces), (3, 80))
    w = rng.dirichlet(np.ones(3), (3, 80))
    on_bodies = np.einsum("bnk,bnkc->bnc", w, bodies[np.arange(3)[:, None, None], faces[f]]).reshape(-1, 3)
    targets = np.concatenate([on_bodies,
                              rng.uniform([50, -5, 0], [55, 5, 3], (50, 3)),
                              rng.uniform([-10, -10, 20], [10, 10, 30], (10, 3))])
    d = targets - origin
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = rc.cast(origin, d, 120.0)

    tri = np.concatenate([football.vertices.astype(float)[football.faces]]
                         + [b.astype(float)[faces] for b in bodies])
    t_ref, i_ref = moller_trumbore(np.broadcast_to(origin, d.shape), d, tri)
    nf = len(football.faces)
    body_ref = np.where(i_ref < 0, -2, np.where(i_ref < nf, -1, (i_ref - nf) // len(faces)))
    face_ref = np.where(i_ref < nf, i_ref, (i_ref - nf) % len(faces))
    hit = np.isfinite(t_ref)
    assert (h.body >= 0).sum() > 150 and (h.body == -1).sum() > 30 and (h.body == -2).sum() >= 10
    np.testing.assert_array_equal(h.body, body_ref)
    np.testing.assert_array_equal(np.isfinite(h.distance), hit)
    np.testing.assert_allclose(h.distance[hit], t_ref[hit], atol=1e-4)  # 0.1 mm
    np.testing.assert_array_equal(h.face[hit], face_ref[hit])


def test_hits_lie_on_the_surface_from_outside_and_stop_at_the_first(football, standing, faces):
    sensor = np.array([0.0, 0.0, 1.0])  # at hip height, so that `front` hides most of `back`
    d = scan_pattern(presets()["os1-128-2048"], 0).directions.astype(np.float64)
    front = place(standing[0], (15.0, 0.0), np.pi / 2)
    back = place(standing[1], (18.0, 0.0), np.pi / 2)  # straight behind `front`
    side = place(standing[2], (12.0, 6.0), 0.0)
    rc = Raycaster(football, faces, max_bodies=3, device="cpu")

    rc.set_bodies(np.stack([front, back, side]))
    h = rc.cast(sensor, d, 120.0)
    on = h.body >= 0
    counts = np.bincount(h.body[on])
    assert counts[0] > 100 and counts[2] > 100 and counts[1] > 0  # `back` peeks out at the sides
    bodies = np.stack([front, back, side]).astype(np.float64)
    tri = bodies[h.body[on][:, None], faces[h.face[on]]]  # (n, 3, 3) the hit triangles
    p = sensor + h.distance[on, None].astype(np.float64) * d[on]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.abs(np.einsum("ij,ij->i", p - tri[:, 0], n)).max() < 1e-3  # on the triangle's plane
    u, v = h.bary[on, 0, None], h.bary[on, 1, None]
    q = (1 - u - v) * tri[:, 0] + u * tri[:, 1] + v * tri[:, 2]
    assert np.linalg.norm(q - p, axis=1).max() < 1e-3  # barycentrics rebuild the hit point
    assert (np.einsum("ij,ij->i", d[on], n) < 0).all()  # every body hit enters through an outer face
    np.testing.assert_allclose(h.cos_incidence[on], np.abs(np.einsum("ij,ij->i", d[on], n)), atol=1e-4)

    singles = []
    for b in (front, back, side):
        rc.set_bodies(b[None])
        singles.append(rc.cast(sensor, d, 120.0))
    nearest = np.minimum.reduce([s.distance for s in singles])
    np.testing.assert_allclose(h.distance, nearest, rtol=0, atol=1e-5)  # first surface, whatever else
    hidden = (singles[1].body == 0) & (h.body == 0)  # rays that reach `back` alone but hit `front`
    assert hidden.sum() > 0.6 * (singles[1].body == 0).sum()
    assert ((h.body == 1) <= (singles[1].body == 0)).all()


def test_points_per_body_match_field_notes(football, standing, faces):
    """One OS1-128 at 6 m (pitched 12 deg down so that the near body is in view): the field's
    measured ~200 / 28 / 8 points on a standing body at 10 / 30 / 60 m with 2048 columns, half with 1024."""
    rc = Raycaster(football, faces, max_bodies=1, device="cpu")
    origin = np.array([0.0, 0.0, 6.0])
    counts = {}
    for cols in (1024, 2048):
        spec = presets()[f"os1-128-{cols}"]
        d = scan_pattern(spec, 0).directions @ rotation_from_ypr(0, 12, 0).T
        for dist in (10, 30, 60):
            n = []
            for yaw in (0.0, np.pi / 4, np.pi / 2):  # facing the sensor, turned, side-on
                for az in (0.1, 0.1 + np.pi / cols):  # on a column and between two
                    rc.set_bodies(place(standing[0], dist * np.array([np.cos(az), np.sin(az)]),
                                        az - np.pi / 2 + yaw)[None])
                    n.append((rc.cast(origin, d, spec.max_range_m).body == 0).sum())
            counts[cols, dist] = np.mean(n)
    for dist, expected in ((10, 200), (30, 28), (60, 8)):
        assert 0.6 * expected <= counts[2048, dist] <= 1.4 * expected, counts
        assert 0.6 * expected / 2 <= counts[1024, dist] <= 1.4 * expected / 2, counts


def test_unused_slots_are_never_hit(football, standing, faces):
    rc = Raycaster(football, faces, max_bodies=5, device="cpu")
    d = scan_pattern(presets()["os1-64-1024"], 0).directions @ rotation_from_ypr(0, 12, 0).T
    b = [place(standing[i], (12.0 + 3 * i, 2.0 * i - 2.0), 0.5 * i) for i in range(3)]
    rc.set_bodies(np.stack(b))
    three = rc.cast(np.array([0, 0, 6.0]), d, 120.0)
    assert set(np.unique(three.body)) == {-2, -1, 0, 1, 2}
    rc.set_bodies(np.stack(b[:1]))
    one = rc.cast(np.array([0, 0, 6.0]), d, 120.0)
    assert set(np.unique(one.body)) == {-2, -1, 0}
    np.testing.assert_array_equal(one.body == 0, three.body == 0)  # nothing is in front of body 0
    rc.set_bodies(np.zeros((0, len(standing[0]), 3), np.float32))
    assert (rc.cast(np.array([0, 0, 6.0]), d, 120.0).body < 0).all()
    with pytest.raises(ValueError, match="body vertices"):
        rc.set_bodies(np.zeros((6, len(standing[0]), 3), np.float32))


# --- sensors -------------------------------------------------------------------------------------

def test_patterns_sizes_and_timestamps():
    sizes = {"os1-128-1024": (128, 1024), "os1-128-2048": (128, 2048), "os1-64-1024": (64, 1024),
             "os1-64-2048": (64, 2048), "vlp-16": (16, 1800)}
    specs = presets()
    assert set(specs) == set(sizes) | {"livox-avia-like"}
    for name, (rings, cols) in sizes.items():
        spec = specs[name]
        p = scan_pattern(spec, 7)
        assert len(p.directions) == rings * cols == spec.points_per_sweep
        assert p.directions.dtype == np.float32 and p.time_offset_ns.dtype == np.int64
        assert p.ring.dtype == np.uint16 and p.column.dtype == np.uint32
        assert p.ring.max() == rings - 1 and p.column.max() == cols - 1
        np.testing.assert_allclose(np.linalg.norm(p.directions, axis=1), 1, atol=1e-6)
        el = np.degrees(np.arcsin(p.directions[:, 2]))
        assert el.max() - el.min() == pytest.approx(45.0 if "os1" in name else 30.0, abs=0.01)
        per_col = p.time_offset_ns.reshape(cols, rings)
        assert (per_col == per_col[:, :1]).all()  # a column fires at once
        assert (np.diff(per_col[:, 0]) > 0).all() and per_col[0, 0] == 0
        assert per_col[-1, 0] < spec.period_ns == 100_000_000
        np.testing.assert_array_equal(p.column.reshape(cols, rings)[:, 0], np.arange(cols))
    vlp = np.degrees(np.arcsin(scan_pattern(specs["vlp-16"], 0).directions[:16, 2]))
    np.testing.assert_allclose(vlp, np.arange(-15, 16, 2), atol=1e-4)


def test_livox_pattern_is_non_repetitive_and_fills_in():
    spec = presets()["livox-avia-like"]
    sweeps = [scan_pattern(spec, k) for k in range(10)]
    p0 = sweeps[0]
    assert len(p0.directions) == 24000 and p0.ring.max() == 5
    assert (np.diff(p0.time_offset_ns) >= 0).all() and p0.time_offset_ns[-1] < spec.period_ns
    np.testing.assert_array_equal(scan_pattern(spec, 3).directions, sweeps[3].directions)  # deterministic
    assert not np.allclose(p0.directions, sweeps[1].directions, atol=1e-3)
    d = np.concatenate([s.directions for s in sweeps])
    off_axis = np.degrees(np.arccos(np.clip(d[:, 0], -1, 1)))
    assert off_axis.max() <= 70.4 / 2 + 1e-3

    def covered(dirs):  # 0.5 degree cells of the (y, z) angle plane that got a shot
        cells = np.floor(np.degrees(np.arctan2(dirs[:, 1:], dirs[:, :1])) / 0.5).astype(int)
        return len(np.unique(cells, axis=0))

    one, ten = covered(p0.directions), covered(d)
    assert ten > 1.5 * one, (one, ten)


def test_shipped_rigs_load_and_face_the_field():
    for name in RIGS:
        rig = load_rig(name)
        assert len({s.name for s in rig}) == len(rig) and len({s.phase_ns for s in rig}) == len(rig)
        for s in rig:
            np.testing.assert_allclose(s.rotation @ s.rotation.T, np.eye(3), atol=1e-12)
            forward = s.rotation[:, 0]
            assert forward[2] < 0  # pitched down
            assert forward[:2] @ -s.position[:2] > 0.7 * np.linalg.norm(s.position[:2])  # towards the centre
    four = load_rig("football-4x-os1-128")
    assert [s.spec.model for s in four] == ["os1-128-1024"] * 4
    assert all(s.position[2] == 6.0 and (abs(s.position[0]) > 52.5 or abs(s.position[1]) > 34) for s in four)  # outside the pitch
    assert rotation_from_ypr(0, 10, 0)[2, 0] == pytest.approx(-np.sin(np.radians(10)))  # +pitch = nose down


def test_rig_defaults_and_overrides(tmp_path):
    f = tmp_path / "rig.yaml"
    f.write_text(
        "sensors:\n"
        "  - {name: a, preset: os1-64-2048, overrides: {range_noise_m: 0.05, rate_hz: 20},\n"
        "     pose: {x: 1, y: 2, z: 3, yaw_deg: 90}}\n"
        "  - {name: b, preset: vlp-16, pose: {x: 0, y: 0, z: 3, yaw_deg: 0, roll_deg: 5}}\n"
    )
    a, b = load_rig(f)
    assert a.spec.range_noise_m == 0.05 and a.spec.rate_hz == 20 and a.spec.period_ns == 50_000_000
    assert a.spec.columns == 2048 and presets()["os1-64-2048"].range_noise_m != 0.05
    np.testing.assert_allclose(a.rotation @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert a.phase_ns == 0 and b.phase_ns == presets()["vlp-16"].period_ns // 2  # spread over a period
    assert b.sweep_start_ns(3) == b.phase_ns + 3 * 100_000_000


@pytest.mark.parametrize("sensor, message", [
    ("{name: a, preset: os1-128-4096, pose: {x: 0, y: 0, z: 6, yaw_deg: 0}}",
     "rig.yaml: sensors[1].preset: unknown value 'os1-128-4096' (did you mean 'os1-128-2048'?)"),
    ("{name: a, preset: os1-128-1024, overrides: {colums: 2048}, pose: {x: 0, y: 0, z: 6, yaw_deg: 0}}",
     "rig.yaml: sensors[1].overrides: unknown key 'colums' (did you mean 'columns'?)"),
    ("{name: a, preset: os1-128-1024, pose: {x: 0, y: 0, z: 6, yaw_deg: abc}}",
     "rig.yaml: sensors[1].pose.yaw_deg: expected a number, got 'abc'"),
    ("{name: a, preset: os1-128-1024}", "rig.yaml: sensors[1]: missing key 'pose'"),
    ("{name: a, preset: os1-128-1024, overrides: {dropout: 1.5}, pose: {x: 0, y: 0, z: 6, yaw_deg: 0}}",
     "rig.yaml: sensors[1].overrides.dropout: expected a number in [0, 1], got 1.5"),
    ("{name: ok, preset: vlp-16, pose: {x: 0, y: 0, z: 6, yaw_deg: 0}}",
     "rig.yaml: sensors[1].name: duplicate sensor name 'ok'"),
    ("{name: a, preset: vlp-16, overrides: {points_per_frame: 10}, pose: {x: 0, y: 0, z: 6, yaw_deg: 0}}",
     "rig.yaml: sensors[1].overrides.points_per_frame: applies to livox sensors only"),
])
def test_bad_rig_configs_name_file_and_key(tmp_path, monkeypatch, sensor, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "rig.yaml").write_text(
        "sensors:\n  - {name: ok, preset: vlp-16, pose: {x: 0, y: 0, z: 6, yaw_deg: 0}}\n" f"  - {sensor}\n")
    with pytest.raises(ConfigError) as e:
        load_rig(tmp_path / "rig.yaml")
    assert str(e.value).startswith(message) and "\n" not in str(e.value)


def test_bad_venue_and_missing_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    from sportcap.config import CONFIG_DIR

    text = (CONFIG_DIR / "venues" / "basketball.yaml").read_text()
    (tmp_path / "court.yaml").write_text(text.replace("ring_height_m: 3.05", "ring_height_m: [3]"))
    with pytest.raises(ConfigError, match=r"^court.yaml: hoop.ring_height_m: expected a number, got a list$"):
        load_venue(tmp_path / "court.yaml")
    (tmp_path / "court.yaml").write_text(text.replace("sport: basketball", "sport: handball"))
    with pytest.raises(ConfigError, match=r"^court.yaml: sport: unknown value 'handball'"):
        load_venue(tmp_path / "court.yaml")
    (tmp_path / "court.yaml").write_text(text.replace("  stand: 0.4", "  stands: 0.4"))
    with pytest.raises(ConfigError, match=r"reflectivity: unknown key 'stands' \(did you mean 'stand'\?\)"):
        load_venue(tmp_path / "court.yaml")
    (tmp_path / "court.yaml").write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match=r"^court.yaml: invalid YAML: line \d+"):
        load_venue(tmp_path / "court.yaml")
    with pytest.raises(ConfigError, match=r"no-such-venue: no such file.*known: basketball, football"):
        load_venue("no-such-venue")
    with pytest.raises(ConfigError, match=r"known: .*football-4x-os1-128"):
        load_rig("football-16x")
