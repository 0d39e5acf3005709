"""Sparkle's surface structure: vertex labels, 32 anchors chosen from data, and M_J2A.

Anchor selection (ours; the paper says only "PCA-based", after Ma et al. 2023): over many posed
bodies, take the leading principal directions of the root-relative vertex positions and pick
vertices by a block-pivoted QR on them (Q-DEIM, Drmac & Gugercin 2016, three columns per vertex):
each pick is the vertex whose three coordinates carry the most principal variation not yet
explained by the anchors already picked. That is the vertex subset from which the whole mesh is
best linearly predictable. There are exactly 3 x (anchors) directions, so every pick, the last
included, is made on real signal: with fewer, the residual is spent before the last picks and they
fall to rounding noise, which differs between CPUs (the asset would not regenerate elsewhere).

Two constraints make the anchors useful to the swing-twist solver: every joint whose twist only
anchors can fix gets at least one (leaf joints two), and an anchor must sit on a rigid part of its
segment (skinning weight >= `rigid`), off the bone axis.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sportcap.body.asset import SparkleStructure
from sportcap.body.skeleton import NUM_ANCHORS, NUM_JOINTS, PARENTS, children


def vertex_joint_labels(weights: np.ndarray) -> np.ndarray:
    """V x J skinning weights to V joint labels.

    The paper labels a vertex by its nearest joint; we take the joint whose transform moves it
    most, so a label always names the segment the point follows (what the solver assumes).
    """
    return weights.argmax(1)


def anchor_quotas() -> np.ndarray:
    """Minimum anchors per joint so the solver can fix every rotation (24,).

    Joints with two or more children (pelvis, spine3) get their twist from the other children;
    single-child joints need one anchor off the bone; leaf joints need two (bone and twist).
    """
    kids = children(PARENTS)
    return np.array([0 if len(k) >= 2 else (1 if k else 2) for k in kids])


class AnchorPicks(NamedTuple):
    """The picks and how safely each was made (all n_anchors,).

    explained: the share of the principal variation the pick removed (the directions sum to 1);
        a pick made after the residual is spent explains ~1e-30 and is chosen on rounding noise.
    margin: how far the pick's score beats the best other candidate, relative to it; far above
        float64 rounding (1e-12) means no machine picks otherwise.
    """

    vertices: np.ndarray
    explained: np.ndarray
    margin: np.ndarray


def select_anchors(
    posed: np.ndarray,
    rest_vertices: np.ndarray,
    rest_joints: np.ndarray,
    weights: np.ndarray,
    n_anchors: int = NUM_ANCHORS,
    n_components: int | None = None,
    rigid: float = 0.97,
    min_axis_distance: float = 0.03,
    min_separation: float = 0.05,
) -> AnchorPicks:
    """Pick anchor vertices.

    Args:
        posed: N x V x 3 posed bodies, root-relative (many poses and shapes), N >= 3 x n_anchors.
        rest_vertices: V x 3 and rest_joints: 24 x 3 of the mean body (for bone-axis distances).
        weights: V x 24 skinning weights.
        n_components: principal directions kept (default 3 x n_anchors).
    Returns:
        AnchorPicks: n_anchors vertex indices in the order picked, with each pick's diagnostics.
    """
    N, V, _ = posed.shape
    n_components = n_components or 3 * n_anchors
    if N < n_components:
        raise ValueError(f"select_anchors: {N} posed bodies cannot give {n_components} principal directions")
    labels = vertex_joint_labels(weights)
    # 1. principal directions of the posed-vertex cloud: components x (V*3)
    X = posed.reshape(N, -1) - posed.reshape(N, -1).mean(0)
    evals, U = np.linalg.eigh(X @ X.T)  # N x N Gram matrix: far cheaper than an SVD when N << 3V
    top = np.argsort(evals)[::-1][:n_components]
    Vt = (U[:, top].T @ X) / np.sqrt(np.maximum(evals[top], 1e-12))[:, None]
    residual = Vt.reshape(len(top), V, 3)
    # 2. eligibility: rigidly carried by its joint and off the joint's bone axis
    w_own = weights[np.arange(V), labels]
    kids = children(PARENTS)
    axis_dist = np.full(V, np.inf)
    for j in range(NUM_JOINTS):
        if len(kids[j]) == 1:
            sel = labels == j
            b = rest_joints[kids[j][0]] - rest_joints[j]
            b = b / np.linalg.norm(b)
            d = rest_vertices[sel] - rest_joints[j]
            axis_dist[sel] = np.linalg.norm(d - (d @ b)[:, None] * b, axis=1)
    quota = anchor_quotas()
    eligible = (axis_dist >= min_axis_distance) & (w_own >= rigid)
    for j in np.flatnonzero(quota):  # a joint with too few rigid vertices takes its most rigid ones
        own = labels == j
        if (eligible & own).sum() < 4 * quota[j]:
            cut = np.sort(w_own[own & (axis_dist >= min_axis_distance)])[-8 * quota[j]:][0]
            eligible |= own & (axis_dist >= min_axis_distance) & (w_own >= cut)
    chosen: list[int] = []
    margins: list[float] = []
    explained: list[float] = []
    need = quota.copy()
    # 3. block-pivoted QR: greedy, quotas first, then free picks
    for _ in range(n_anchors):
        score = (residual**2).sum(axis=(0, 2))
        ok = eligible.copy()
        if need.sum() > 0:
            ok &= need[labels] > 0
        for c in chosen:
            ok &= np.linalg.norm(rest_vertices - rest_vertices[c], axis=1) >= min_separation
        masked = np.where(ok, score, -1.0)
        v = int(np.argmax(masked))
        masked[v] = -1.0
        margins.append(float((score[v] - masked.max()) / score[v]))
        chosen.append(v)
        need[labels[v]] = max(0, need[labels[v]] - 1)
        Q, _ = np.linalg.qr(residual[:, v, :])  # components x 3, orthonormal
        flat = residual.reshape(len(Q), -1)
        proj = Q.T @ flat
        explained.append(float((proj**2).sum() / len(top)))
        flat -= Q @ proj
    return AnchorPicks(np.array(chosen, dtype=np.int64), np.array(explained), np.array(margins))


def fit_m_j2a(joints: np.ndarray, anchors: np.ndarray, ridge: float = 1e-6) -> np.ndarray:
    """Least-squares joint-to-anchor map with columns summing to one (translation-equivariant).

    Args:
        joints: N x 24 x 3, anchors: N x K x 3 (posed bodies, any placement).
    Returns:
        M 24 x K with anchors ~= M.T @ joints (the paper's A_init = J_op M_J2A).
    """
    J = joints.transpose(0, 2, 1).reshape(-1, NUM_JOINTS)  # (N*3) x 24
    A = anchors.transpose(0, 2, 1).reshape(-1, anchors.shape[1])  # (N*3) x K
    kkt = np.block([[J.T @ J + ridge * np.eye(NUM_JOINTS), np.ones((NUM_JOINTS, 1))], [np.ones((1, NUM_JOINTS)), np.zeros((1, 1))]])
    rhs = np.vstack([J.T @ A, np.ones((1, A.shape[1]))])
    return np.linalg.solve(kkt, rhs)[:NUM_JOINTS]


def build_structure(weights: np.ndarray, anchor_vertices: np.ndarray, m_j2a: np.ndarray) -> SparkleStructure:
    labels = vertex_joint_labels(weights)
    return SparkleStructure(
        anchor_vertices=anchor_vertices, anchor_joints=labels[anchor_vertices], vertex_joints=labels, m_j2a=m_j2a
    )
