"""Static venue meshes: a football pitch with goals and corner flags, a basketball court with hoops.

Venue frame: origin at the centre of the field on the ground, z up, metres, x along the length
(the goals / hoops sit at x = +-length/2). Geometry is generated in numpy from the dimensions in
`configs/venues/<name>.yaml`; every closed part (boxes, tubes, torus) has outward-facing winding,
the ground faces up and the arena walls face inwards.
"""

from __future__ import annotations

import os

import numpy as np

from sportcap.config import Choice, Number, Variant, find_config, load_yaml
from sportcap.records import Venue

FOOTBALL_MATERIALS = ("ground", "goal", "flag")
BASKETBALL_MATERIALS = ("ground", "wall", "hoop", "backboard", "stand")

_pos = Number(lo=1e-3)
_refl = Number(0.0, 1.0)
_common = {
    "name": str,
    "field": {"length_m": _pos, "width_m": _pos},
    "activity_margin_m": Number(lo=0.0),
}
VENUE_SCHEMA = Variant("sport", {
    "football": {
        **_common,
        "sport": Choice(("football",)),
        "ground": {"length_m": _pos, "width_m": _pos},
        "goal": {
            "width_m": _pos, "height_m": _pos, "post_diameter_m": _pos,
            "depth_top_m": _pos, "depth_bottom_m": _pos, "frame_diameter_m": _pos,
        },
        "corner_flag": {"height_m": _pos, "pole_diameter_m": _pos, "flag_width_m": _pos, "flag_height_m": _pos},
        "reflectivity": {m: _refl for m in FOOTBALL_MATERIALS},
    },
    "basketball": {
        **_common,
        "sport": Choice(("basketball",)),
        "walls": {"distance_m": _pos, "height_m": _pos},
        "hoop": {
            "ring_height_m": _pos, "ring_inner_diameter_m": _pos, "ring_rod_diameter_m": _pos,
            "ring_centre_from_baseline_m": _pos, "backboard_from_baseline_m": _pos,
            "backboard_width_m": _pos, "backboard_height_m": _pos, "backboard_bottom_m": _pos,
            "backboard_thickness_m": _pos, "support_from_baseline_m": _pos,
        },
        "reflectivity": {m: _refl for m in BASKETBALL_MATERIALS},
    },
})


def load_venue(name_or_path: str | os.PathLike) -> Venue:
    """A shipped venue by name ("football", "basketball") or a venue YAML file by path."""
    cfg = load_yaml(find_config("venues", name_or_path), VENUE_SCHEMA)
    length, width = cfg["field"]["length_m"], cfg["field"]["width_m"]
    if cfg["sport"] == "football":
        materials, parts = FOOTBALL_MATERIALS, _football_parts(cfg)
    else:
        materials, parts = BASKETBALL_MATERIALS, _basketball_parts(cfg)
    vertices, faces, face_material = _merge(parts, materials)
    hx, hy = length / 2 + cfg["activity_margin_m"], width / 2 + cfg["activity_margin_m"]
    return Venue(
        name=cfg["name"],
        sport=cfg["sport"],
        field_length_m=length,
        field_width_m=width,
        activity_zone=_frozen(np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])),
        vertices=_frozen(vertices),
        faces=_frozen(faces),
        face_material=_frozen(face_material),
        materials=materials,
        reflectivity=_frozen(np.array([cfg["reflectivity"][m] for m in materials], dtype=np.float32)),
    )


# A part is (vertices (n, 3), faces (m, 3), material name).
Part = tuple[np.ndarray, np.ndarray, str]


def _football_parts(cfg: dict) -> list[Part]:
    L, W = cfg["field"]["length_m"], cfg["field"]["width_m"]
    g, f = cfg["goal"], cfg["corner_flag"]
    parts = [(*_ground(cfg["ground"]["length_m"], cfg["ground"]["width_m"]), "ground")]
    r, rf = g["post_diameter_m"] / 2, g["frame_diameter_m"] / 2
    for s in (-1.0, 1.0):
        x = s * L / 2  # posts centred on the goal line
        yp, top = g["width_m"] / 2 + r, g["height_m"] + r  # post centre y, crossbar centre z
        xt, xb = x + s * g["depth_top_m"], x + s * g["depth_bottom_m"]
        tubes = [
            ((x, -yp, 0), (x, -yp, top + r), r), ((x, yp, 0), (x, yp, top + r), r),
            ((x, -yp, top), (x, yp, top), r),
            # back frame: top supports, slanted rear stanchions, ground frame
            ((x, -yp, top), (xt, -yp, top), rf), ((x, yp, top), (xt, yp, top), rf),
            ((xt, -yp, top), (xb, -yp, rf), rf), ((xt, yp, top), (xb, yp, rf), rf),
            ((x, -yp, rf), (xb, -yp, rf), rf), ((x, yp, rf), (xb, yp, rf), rf),
            ((xb, -yp, rf), (xb, yp, rf), rf),
        ]
        parts += [(*_tube(np.array(a, float), np.array(b, float), rad), "goal") for a, b, rad in tubes]
        for sy in (-1.0, 1.0):
            y, rp, h = sy * W / 2, f["pole_diameter_m"] / 2, f["height_m"]
            parts.append((*_tube(np.array([x, y, 0.0]), np.array([x, y, h]), rp), "flag"))
            # the flag hangs from the top of the pole, away from the field
            lo = (x - 0.005, y - sy * rp - sy * f["flag_width_m"], h - f["flag_height_m"])
            hi = (x + 0.005, y - sy * rp, h)
            parts.append((*_box(np.minimum(lo, hi), np.maximum(lo, hi)), "flag"))
    return parts


def _basketball_parts(cfg: dict) -> list[Part]:
    L, W = cfg["field"]["length_m"], cfg["field"]["width_m"]
    h, wall = cfg["hoop"], cfg["walls"]
    hx, hy, wh = L / 2 + wall["distance_m"], W / 2 + wall["distance_m"], wall["height_m"]
    parts = [(*_ground(2 * hx, 2 * hy), "ground")]
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        parts.append((*_wall(a, b, wh), "wall"))
    bw, bh, bt = h["backboard_width_m"], h["backboard_height_m"], h["backboard_thickness_m"]
    z0, zr = h["backboard_bottom_m"], h["ring_height_m"]
    rod = h["ring_rod_diameter_m"] / 2
    R = h["ring_inner_diameter_m"] / 2 + rod  # centreline radius of the ring
    for s in (-1.0, 1.0):
        xf = s * (L / 2 - h["backboard_from_baseline_m"])  # backboard front face
        xr = s * (L / 2 - h["ring_centre_from_baseline_m"])  # ring centre
        xp = s * (L / 2 + h["support_from_baseline_m"])  # support column
        zm = z0 + bh / 2
        parts.append((*_box_between((xf, -bw / 2, z0), (xf + s * bt, bw / 2, z0 + bh)), "backboard"))
        parts.append((*_torus(np.array([xr, 0.0, zr]), R, rod), "hoop"))
        parts.append((*_box_between((xf, -0.05, zr - 0.03), (xr + s * R, 0.05, zr)), "hoop"))  # ring bracket
        parts.append((*_box_between((xp - 0.6, -0.5, 0), (xp + 0.6, 0.5, 0.5)), "stand"))  # weighted base
        parts.append((*_box_between((xp - 0.15, -0.15, 0.5), (xp + 0.15, 0.15, zm + 0.1)), "stand"))
        parts.append((*_box_between((xf + s * bt, -0.1, zm - 0.1), (xp, 0.1, zm + 0.1)), "stand"))  # arm
    return parts


def _merge(parts: list[Part], materials: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate parts into vertices (V, 3) float32, faces (F, 3) int32, face material (F,) int8."""
    verts, faces, mats, n = [], [], [], 0
    for v, f, m in parts:
        verts.append(v)
        faces.append(f + n)
        mats.append(np.full(len(f), materials.index(m), dtype=np.int8))
        n += len(v)
    return (np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.int32),
            np.concatenate(mats))


def _ground(length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """A z = 0 rectangle centred on the origin, facing up: 4 vertices, 2 faces."""
    hx, hy = length / 2, width / 2
    v = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], dtype=float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _wall(a: np.ndarray, b: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A vertical rectangle from floor point a to b (counter-clockwise corners), facing the origin."""
    v = np.array([[a[0], a[1], 0], [b[0], b[1], 0], [b[0], b[1], height], [a[0], a[1], height]], dtype=float)
    return v, np.array([[0, 2, 1], [0, 3, 2]])


def _box(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box from corner lo to hi: 8 vertices, 12 outward faces."""
    c = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=float)
    v = np.asarray(lo, float) + c * (np.asarray(hi, float) - np.asarray(lo, float))
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return v, np.array([t for a, b, c_, d in quads for t in ((a, b, c_), (a, c_, d))])


def _box_between(p: tuple, q: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box spanned by two opposite corners given in any order."""
    return _box(np.minimum(p, q), np.maximum(p, q))


def _tube(a: np.ndarray, b: np.ndarray, radius: float, sides: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Closed cylinder from point a to b: 2 * sides + 2 vertices, 4 * sides outward faces."""
    axis = (b - a) / np.linalg.norm(b - a)
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    ang = 2 * np.pi * np.arange(sides) / sides
    ring = radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    v = np.concatenate([a + ring, b + ring, [a, b]])
    i = np.arange(sides)
    j = (i + 1) % sides
    ca, cb = 2 * sides, 2 * sides + 1
    faces = np.concatenate([
        np.stack([i, j, sides + j], 1), np.stack([i, sides + j, sides + i], 1),  # side
        np.stack([np.full(sides, ca), j, i], 1), np.stack([np.full(sides, cb), sides + i, sides + j], 1),  # caps
    ])
    return v, faces


def _torus(centre: np.ndarray, R: float, r: float, n_major: int = 48, n_minor: int = 8):
    """Torus around the z axis through `centre`: n_major * n_minor vertices, twice as many outward faces."""
    u = 2 * np.pi * np.arange(n_major) / n_major
    w = 2 * np.pi * np.arange(n_minor) / n_minor
    U, Wm = np.meshgrid(u, w, indexing="ij")
    rho = R + r * np.cos(Wm)
    v = np.stack([rho * np.cos(U), rho * np.sin(U), r * np.sin(Wm)], -1).reshape(-1, 3) + centre
    i, k = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + k
    b = ((i + 1) % n_major) * n_minor + k
    c = ((i + 1) % n_major) * n_minor + (k + 1) % n_minor
    d = i * n_minor + (k + 1) % n_minor
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, faces


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
