"""Identity switches by cause: what happened to a player between the two matches that gave him
different track ids. The tracking benchmark reports them so that a change to the tracker can be
judged on the failures it is meant to fix (motmetrics counts switches but says nothing of why).
"""

from __future__ import annotations

import numpy as np

from sportcap.evaluate.tracks_io import TrackSet

CAUSES = ("contact", "occlusion", "zone", "other")


def zone_margin(xy: np.ndarray, zone: np.ndarray) -> np.ndarray:
    """(N,) signed distance (m) of (N, 2) points inside a convex counter-clockwise (K, 2) polygon
    to its nearest edge line: positive inside, negative outside."""
    a, b = zone, np.roll(zone, -1, axis=0)
    e = b - a
    inward = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1, keepdims=True)
    return ((xy[:, None, :] - a[None]) * inward[None]).sum(-1).min(1)


def switch_causes(result: dict, gt: TrackSet, zone: np.ndarray, contact_m: float = 1.0, edge_m: float = 1.0,
                  lookback_s: float = 2.0) -> dict[str, int]:
    """Each identity switch of an `evaluate` result on `gt` (a player matched to another track
    than at his previous match, motmetrics' definition), by cause, the first that holds over the
    frames from `lookback_s` before that previous match to the switch (CLEAR matching keeps a
    match while it is within its gate, so tracks that traded players in contact show the switch
    only when the players part, often through a frame or two where one is hidden):

    1. zone: he came within edge_m of the edge of the (K, 2) activity zone, or left it;
    2. contact: another player was within contact_m of him;
    3. occlusion: he went unmatched for a frame or more (hidden, or missed by the detector);
    4. other: none of these (tracks that traded players in the open).

    Returns a count per cause (CAUSES); their sum is the switch count.
    """
    pf = result["per_frame"]
    frame, who, track = (np.asarray(pf[k], np.int64) for k in ("match_frame", "match_gt", "match_pred"))
    order = np.lexsort((frame, who))
    frame, who, track = frame[order], who[order], track[order]
    switch = np.flatnonzero((who[1:] == who[:-1]) & (track[1:] != track[:-1]))
    counts = dict.fromkeys(CAUSES, 0)
    stamps, gt_frames = np.asarray(pf["timestamps_ns"], np.int64), pf["gt_frames"]
    for s in switch:
        g, f0, f1 = who[s], frame[s], frame[s + 1]
        near = zone_edge = False
        for k in range(int(np.searchsorted(stamps, stamps[f0] - lookback_s * 1e9)), f1 + 1):
            ids, pos = gt.frame_ids[gt_frames[k]], gt.positions[gt_frames[k]][:, :2]
            me = pos[ids == g]
            if not len(me):
                continue
            zone_edge |= bool(zone_margin(me, zone)[0] < edge_m)
            others = pos[ids != g]
            near |= bool(len(others) and np.linalg.norm(others - me[0], axis=1).min() < contact_m)
        cause = "zone" if zone_edge else "contact" if near else "occlusion" if f1 - f0 > 1 else "other"
        counts[cause] += 1
    return counts
