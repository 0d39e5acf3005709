"""Exact ray casting against the static venue and moving bodies with warp (CPU, or CUDA if present).

Two warp meshes: the venue (built once) and one mesh holding every body slot (max_bodies copies of
the body faces, slot s using vertices s * V .. (s + 1) * V - 1). Moving bodies only rewrite the
points and refit the BVH: a refit takes a few ms (tools/bench_raycast.py) where a rebuild costs hundreds.
The body mesh is built with one BVH group per slot, so each body gets its own subtree and a slot's
tree stays tight wherever the other bodies go. Each ray queries both meshes and keeps the nearer hit.
Coordinates stay venue-local: float32 is exact to well under a millimetre within ~100 m.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from dataclasses import dataclass

import numpy as np
import warp as wp

from sportcap.records import Venue

# Warp prints its init banner on stdout at INFO; it finds its kernel cache through WARP_CACHE_PATH itself.
wp.config.log_level = wp.LOG_WARNING


def init_warp() -> None:
    """wp.init(), without the native library's "could not find or load the NVIDIA CUDA driver" line
    on a machine that has no driver to find (warp has no switch for it: it is a C fprintf to fd 2)."""
    if ctypes.util.find_library("cuda"):
        wp.init()
        return
    sys.stderr.flush()
    saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


@dataclass(frozen=True)
class Hits:
    """Nearest hit of each of N rays.

    distance (N,) float32, inf where nothing was hit within max_range;
    body (N,) int32 index in set_bodies order, -1 = static scene, -2 = no hit;
    face (N,) int32 face within the body faces (bodies) or venue.faces (static), -1 = no hit;
    bary (N, 2) float32 (u, v): hit = (1 - u - v) * p0 + u * p1 + v * p2 of that face;
    cos_incidence (N,) float32 |cos| of the angle between the ray and the face normal.
    """

    distance: np.ndarray
    body: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    cos_incidence: np.ndarray


@wp.kernel
def _cast_kernel(
    static_mesh: wp.uint64,
    body_mesh: wp.uint64,
    has_bodies: int,
    faces_per_body: int,
    origins: wp.array(dtype=wp.vec3),
    shared_origin: int,
    directions: wp.array(dtype=wp.vec3),
    max_t: float,
    distance: wp.array(dtype=float),
    body: wp.array(dtype=wp.int32),
    face: wp.array(dtype=wp.int32),
    bary: wp.array(dtype=wp.vec2),
    cos_incidence: wp.array(dtype=float),
):
    i = wp.tid()
    o = origins[0]
    if shared_origin == 0:
        o = origins[i]
    d = wp.normalize(directions[i])  # so that t is a distance in metres
    best = max_t
    b = -2
    f = -1
    u = 0.0
    v = 0.0
    c = 0.0
    q = wp.mesh_query_ray(static_mesh, o, d, max_t)
    if q.result:
        best = q.t
        b = -1
        f = q.face
        u = q.u
        v = q.v
        c = wp.abs(wp.dot(q.normal, d))
    if has_bodies != 0:
        qb = wp.mesh_query_ray(body_mesh, o, d, best)
        if qb.result and qb.t < best:
            best = qb.t
            b = qb.face // faces_per_body
            f = qb.face - b * faces_per_body
            u = qb.u
            v = qb.v
            c = wp.abs(wp.dot(qb.normal, d))
    distance[i] = best
    bary[i] = wp.vec2(0.0, 0.0)
    if b == -2:
        distance[i] = wp.inf
    else:
        # warp's (u, v) weight p0 and p1; Hits uses Moller-Trumbore's weights of p1 and p2
        bary[i] = wp.vec2(v, 1.0 - u - v)
    body[i] = b
    face[i] = f
    cos_incidence[i] = c


class Raycaster:
    """Casts rays against a venue and up to `max_bodies` bodies sharing one triangle topology.

    body_faces: (F, 3) faces of one body (V = body_faces.max() + 1 vertices per body).
    device: a warp device name ("cpu", "cuda:0"); None is warp's default (CUDA when present).
    """

    def __init__(self, venue: Venue, body_faces: np.ndarray, max_bodies: int, device: str | None = None):
        init_warp()
        self.device = wp.get_device(device)
        self.venue = venue
        self.max_bodies = int(max_bodies)
        self.body_faces = np.ascontiguousarray(body_faces, dtype=np.int32)
        self.num_body_vertices = int(self.body_faces.max()) + 1
        self.num_bodies = 0
        self._static_points = wp.array(np.ascontiguousarray(venue.vertices, dtype=np.float32), dtype=wp.vec3,
                                       device=self.device)
        self._static = wp.Mesh(self._static_points, wp.array(venue.faces.reshape(-1), dtype=wp.int32,
                                                             device=self.device))
        self._body_points: wp.array | None = None
        self._bodies: wp.Mesh | None = None

    def set_bodies(self, vertices: np.ndarray) -> None:
        """Place the bodies: (P, V, 3) float32 venue-frame vertices, P <= max_bodies.

        Unused slots are collapsed onto a single point (degenerate triangles are never hit). The first
        call with bodies builds the BVH from these poses (each slot's subtree from a real body shape);
        later calls refit it.
        """
        vertices = np.asarray(vertices, dtype=np.float32)
        P, V = len(vertices), self.num_body_vertices
        if vertices.ndim != 3 or vertices.shape[1:] != (V, 3) or P > self.max_bodies:
            raise ValueError(f"expected (P <= {self.max_bodies}, {V}, 3) body vertices, got {vertices.shape}")
        self.num_bodies = P
        if P == 0:
            return
        points = np.empty((self.max_bodies, V, 3), dtype=np.float32)
        points[:P] = vertices
        if self._bodies is None:
            points[P:] = vertices[np.arange(P, self.max_bodies) % P]  # a real shape for every slot's subtree
            self._build_bodies(points)
        # collapse unused slots onto a vertex of the last body: degenerate, and inside its box already
        points[P:] = vertices[P - 1, 0]
        self._body_points.assign(points.reshape(-1, 3))
        self._bodies.refit()

    def _build_bodies(self, points: np.ndarray) -> None:
        F, V = len(self.body_faces), self.num_body_vertices
        slots = np.arange(self.max_bodies, dtype=np.int32)
        indices = (self.body_faces[None] + (slots * V)[:, None, None]).reshape(-1)
        self._body_points = wp.array(points.reshape(-1, 3), dtype=wp.vec3, device=self.device)
        self._bodies = wp.Mesh(
            self._body_points,
            wp.array(indices, dtype=wp.int32, device=self.device),
            groups=wp.array(np.repeat(slots, F), dtype=wp.int32, device=self.device),
        )

    def cast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> Hits:
        """Nearest hits of rays from origins (3,) or (N, 3) along directions (N, 3) (any length, not 0)
        within max_range metres, in the venue frame."""
        d = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)
        o = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        N = len(d)
        if len(o) not in (1, N):
            raise ValueError(f"expected 1 or {N} origins, got {len(o)}")
        dev = self.device
        out = dict(
            distance=wp.empty(N, dtype=float, device=dev),
            body=wp.empty(N, dtype=wp.int32, device=dev),
            face=wp.empty(N, dtype=wp.int32, device=dev),
            bary=wp.empty(N, dtype=wp.vec2, device=dev),
            cos_incidence=wp.empty(N, dtype=float, device=dev),
        )
        has_bodies = self._bodies is not None and self.num_bodies > 0
        wp.launch(_cast_kernel, dim=N, device=dev, inputs=[
            self._static.id,
            self._bodies.id if has_bodies else 0,
            int(has_bodies),
            len(self.body_faces),
            wp.array(o, dtype=wp.vec3, device=dev),
            int(len(o) == 1),
            wp.array(d, dtype=wp.vec3, device=dev),
            float(max_range),
            *out.values(),
        ])
        return Hits(**{k: v.numpy() for k, v in out.items()})
