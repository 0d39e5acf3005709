"""Identity through contact: the kit-intensity cue of the online tracker, the offline pass
(swaps re-decided, broken tracks stitched), and `sportcap process --offline`."""

import json
import subprocess
import sys

import numpy as np
import pytest

from sportcap.records import Detections
from sportcap.track import Tracker, TrackerConfig
from sportcap.track.offline import Stitcher, relabel
from sportcap.track.tracker import CONFIRMED, LOST, TrackState

STEP_NS = 100_000_000  # 10 Hz
LIGHT, DARK = 130.0, 65.0  # the two kits' median intensities


def huddle(rng, frames=80):
    """(K, 2, 2) truth of two players of one stature who walk up to each other (1 m/s), stand in
    contact 0.35 m apart for 2 s, each stepping about, and walk on (1.5 m/s) the way the other came."""
    t = np.arange(frames) * 0.1
    x = np.where(t < 3.0, t - 3.0, np.maximum(t - 5.0, 0.0) * 1.5)
    truth = np.stack([np.column_stack([x, np.full(frames, 0.175)]), np.column_stack([-x, np.full(frames, -0.175)])], 1)
    return truth + rng.normal(0, 0.05, truth.shape) * ((t > 3.0) & (t < 5.0))[:, None, None]


def detections(k, xy, intensity, rng, noise=0.12):
    xy = xy + rng.normal(0, noise, xy.shape)
    return Detections(k * STEP_NS, np.column_stack([xy, np.full(len(xy), 1.8)]), np.tile([0.5, 0.4, 1.8], (len(xy), 1)),
                      np.full(len(xy), 60), np.full(len(xy), 0.95), intensity=intensity)


def owners(tracker, truth, frames):
    """Per reported track id, the players (0 = light, 1 = dark) it was nearest to, frame by frame."""
    seen: dict[int, list[int]] = {}
    for k, det in enumerate(frames):
        for s in tracker.update(det):
            seen.setdefault(s.track_id, []).append(int(np.argmin(np.linalg.norm(truth[k] - s.position[:2], axis=1))))
    return seen


def test_kit_intensity_keeps_opponents_apart_in_contact():
    swapped = {True: 0, False: 0}
    for seed in range(12):
        for kit in (True, False):
            rng = np.random.default_rng(seed)
            truth = huddle(rng)
            light = np.array([LIGHT, DARK]) * rng.uniform(0.93, 1.07, (len(truth), 2)) if kit else np.full((len(truth), 2), np.nan)
            frames = [detections(k, truth[k], light[k], rng) for k in range(len(truth))]
            seen = owners(Tracker(), truth, frames)
            # a track that ends on the other player than it began on swapped them
            swapped[kit] += sum(o[0] != o[-1] for o in seen.values() if len(o) > 10)
    assert swapped[True] == 0, swapped
    assert swapped[False] > 0, swapped  # the test can fail: without the kits, contact confuses them


def state(tid, xy, top=1.8, intensity=LIGHT, n=60, head=float("nan"), life=CONFIRMED):
    return TrackState(tid, np.array([*xy, top]), np.zeros(2), np.array([0.5, 0.4, 1.8]), n, 0.95, life, 10, 10, 0.0,
                      0, (), top, intensity, head)


def test_a_kit_is_not_learned_in_contact():
    # Regression (basketball seed 503, 18.9-24.8 s): a post-up, two opponents 0.45 m apart for 6 s,
    # each split part holding some of the other's kit. Both tracks had a detection of their own,
    # so both learned from the mix: the light track's kit drifted towards the dark one and lost
    # its player when they parted. Nothing is learned while another track is that close.
    rng = np.random.default_rng(0)
    mixed = np.exp(0.5 * (np.log(LIGHT) + np.log(DARK)))  # each part: half of each kit
    tracker = Tracker()
    for k in range(150):
        apart = not 30 <= k < 90
        gap = 3.0 if apart else 0.45
        kits = np.array([LIGHT, DARK]) if apart else np.array([mixed, mixed])
        tracker.update(detections(k, np.array([[-gap / 2, 0.0], [gap / 2, 0.0]]), kits, rng, noise=0.02))
        if k == 89:
            learned = {t.track_id: t.intensity.mean for t in tracker._tracks}
    assert np.allclose(sorted(learned.values()), np.log([DARK, LIGHT]), atol=0.05), learned


def run_stitcher(frames, cfg=None):
    """Stitcher output: per frame {online id: offline id}."""
    s = Stitcher(cfg or TrackerConfig(offline=True))
    out = [m for k, tracks in enumerate(frames) for _, m in s.push(k * STEP_NS, tracks, k)]
    return out + [m for _, m in s.flush()], s


def test_offline_pass_undoes_a_swap_in_contact():
    # Two players, light (id 1) and dark (id 2), meet and part at frame 50; the online tracker
    # gave each the other's id from their closest approach on.
    frames = []
    for k in range(110):
        x = abs(k - 50) * 0.05
        light, dark = (-x, 0.2), (x, -0.2)
        ids = (1, 2) if k < 50 else (2, 1)
        frames.append([state(ids[0], light, 1.70, LIGHT), state(ids[1], dark, 1.90, DARK)])
    maps, s = run_stitcher(frames)
    assert s.swaps == 1 and len(maps) == 110
    for k, (m, tracks) in enumerate(zip(maps, frames)):
        assert {m[t.track_id]: t.intensity for t in tracks} == {1: LIGHT, 2: DARK}, k
    # no swap is made between two players who look alike
    same = [[state(1, (-abs(k - 50) * 0.05, 0.2)), state(2, (abs(k - 50) * 0.05, -0.2))] for k in range(110)]
    maps, s = run_stitcher(same)
    assert s.swaps == 0 and all(m == {1: 1, 2: 2} for m in maps)


def test_offline_pass_tells_team_mates_apart_by_their_heads():
    # Two team-mates of one kit and one stature differ in the skin and hair of their heads (log
    # intensity 0.5 apart); the online tracker traded them in contact. Their heads undo it;
    # without them nothing tells them apart.
    skin = (55.0, 90.0)
    frames = []
    for k in range(110):
        x = abs(k - 50) * 0.05
        ids = (1, 2) if k < 50 else (2, 1)
        frames.append([state(ids[0], (-x, 0.2), 1.8, LIGHT, head=skin[0]), state(ids[1], (x, -0.2), 1.8, LIGHT, head=skin[1])])
    maps, s = run_stitcher(frames)
    assert s.swaps == 1
    assert all({m[t.track_id]: t.head_intensity for t in tracks} == {1: skin[0], 2: skin[1]}
               for m, tracks in zip(maps, frames))
    maps, s = run_stitcher([[state(t.track_id, t.position[:2]) for t in tracks] for tracks in frames])
    assert s.swaps == 0


def test_offline_pass_decides_a_swap_on_what_all_four_windows_show():
    # Regression (basketball seed 506, 16.3 s): track 1 (light) passes track 2 (dark) and comes
    # out dark: the tracker handed it a third, dark player (track 3, who crossed the contact);
    # track 2 is hidden after it (its detections too sparse to show a look). A look it lacks
    # counted zero under both hypotheses, so the exchange cost nothing and won. Told from one
    # after-look, an exchange is made only when no third track in the contact could be the one
    # it shows: here track 3 could, whether his past is dark or unknown.
    def frames(third_kit):
        out = []
        for k in range(110):
            x = abs(k - 50) * 0.05
            row = [state(1, (-x, 0.2), 1.8, LIGHT if k < 50 else DARK)]
            row.append(state(2, (x, -0.2), 1.8, DARK, n=60 if k < 50 else 4))
            row.append(state(3, (0.3, 0.1 * (k - 50)), 1.8, third_kit))
            out.append(row)
        return out

    for third_kit in (DARK, float("nan")):
        maps, s = run_stitcher(frames(third_kit))
        assert s.swaps == 0 and all(m == {1: 1, 2: 2, 3: 3} for m in maps), third_kit
    maps, s = run_stitcher([[r[0], state(2, r[1].position[:2], 1.8, DARK), r[2]] for r in frames(DARK)])  # 2 seen after
    assert s.swaps == 0  # he stayed dark: 1's change is not 2's doing


def test_offline_pass_tells_one_after_look_against_both_pasts():
    # Regression (corner seed 500, 13.4 s): two team-mates of one kit, 1.60 and 1.85 m tall, met
    # in the box and the tracker traded them; one of them was never clear of the heap after it
    # (no look). The other's look after it is his team-mate's past, not his own: exchanged.
    frames = []
    for k in range(110):
        x = abs(k - 50) * 0.05
        ids = (1, 2) if k < 50 else (2, 1)
        tall = state(ids[0], (-x, 0.2), 1.85, LIGHT, head=55.0)
        short = state(ids[1], (x, -0.2), 1.60, LIGHT, head=90.0, n=60 if ids[1] == 2 else 4)
        frames.append([tall, short] if k < 50 else [short, tall])
    maps, s = run_stitcher(frames)
    assert s.swaps == 1
    for k, (m, tracks) in enumerate(zip(maps, frames)):
        assert {m[t.track_id]: t.top for t in tracks} == {1: 1.85, 2: 1.60}, k


def test_offline_pass_looks_further_back_for_a_past_it_lacks():
    # Regression (corner seed 521, 15.1 s): a dark and a light opponent traded in contact; the
    # light one had stood in a heap for the 3 s before it (no clean frame), so his past was
    # unknown and the spell undecided. His look from 3-6 s before decides it.
    frames = []
    for k in range(150):
        x = abs(k - 90) * 0.05
        ids = (1, 2) if k < 90 else (2, 1)
        heap = 40 <= k < 90  # a third track 0.3 m from track 2
        row = [state(ids[0], (-x, 0.2), 1.8, DARK), state(ids[1], (x, -0.2), 1.7, LIGHT)]
        row.append(state(3, (x + 0.3, -0.2) if heap else (30.0, 30.0), 1.75, DARK))
        frames.append(row)
    maps, s = run_stitcher(frames)
    assert s.swaps == 1
    assert all({m[t.track_id]: t.intensity for t in tracks[:2]} == {1: DARK, 2: LIGHT} for m, tracks in zip(maps, frames))
    maps, s = run_stitcher(frames, TrackerConfig(offline=True, offline_window_max_s=3.0))
    assert s.swaps == 0  # the test can fail: within 3 s there is no past to compare


def test_offline_pass_reaches_back_for_a_player_long_seen_with_few_points():
    # Regression (corner seed 561, 25.5 s): a tall dark player (track 1) stood in the goal mouth,
    # seen with a few points (no look) for 7 s before a contact with a crouched light one (track
    # 2), and the tracker traded them; after it, track 2 shows the dark player's look, which
    # contradicts its own past, and track 1 none. The spell was undecided: track 1 had no past
    # within offline_window_max_s. His look from before that, in the frames kept, decides it.
    def frames(seen_early=True, traded=True):
        out = []
        for k in range(160):
            x = abs(k - 95) * 0.05
            ids = (1, 2) if k < 95 or not traded else (2, 1)
            dark_n = 60 if (k < 20 and seen_early) or (k >= 95 and traded) else 4
            light_n = 60 if k < 95 or not traded else 4
            out.append([state(ids[0], (-x, 0.2), 1.75, DARK, n=dark_n), state(ids[1], (x, -0.2), 1.40, LIGHT, n=light_n)])
        return out

    maps, s = run_stitcher(frames())
    assert s.swaps == 1
    assert all({m[t.track_id]: t.intensity for t in tracks} == {1: DARK, 2: LIGHT} for m, tracks in zip(maps, frames()))
    # the test can fail: without his early look, or where track 2 still looks as it did, no exchange
    for variant in (frames(seen_early=False), frames(traded=False)):
        maps, s = run_stitcher(variant)
        assert s.swaps == 0 and all(m == {1: 1, 2: 2} for m in maps)


def test_offline_pass_gives_a_newborn_the_identity_it_took_over():
    # Regression (corner seed 551, 14.5 s): a player (track 1, 1.55 m, pale head)
    # goes to ground beside a taller team-mate (track 2, 1.95 m, dark head); his track moves onto
    # the team-mate's upper body, never clear of him, and he gets a new track (3) once he is up,
    # where he fell. Track 3 is his: it looks as track 1 did, and track 1 no longer does.
    def frames(shadow_top, shadow_head, born=60):
        out = []
        for k in range(150):
            me = (0.02 * k, 0.0)
            mate = (0.02 * k, 0.9)
            row = [state(2, mate, 1.95, LIGHT, head=40.0)]
            if k < 50:
                row.append(state(1, me, 1.55, LIGHT, head=90.0))
            else:  # on the team-mate's far side, 0.3 m from him
                row.append(state(1, (mate[0], mate[1] + 0.3), shadow_top, LIGHT, head=shadow_head))
            if k >= born:
                row.append(state(3, (me[0], me[1] + 0.1), 1.55, LIGHT, head=90.0))
            out.append(row)
        return out

    maps, s = run_stitcher(frames(1.9, 40.0))
    assert s.takeovers == 1 and s.swaps == 0
    # the old track, a ghost on the team-mate's body from the birth on, is withheld (None)
    for k, m in enumerate(maps):
        assert m[2] == 2 and (m[1] == 1 if k < 60 else m == {1: None, 2: 2, 3: 1}), k
    assert s.withheld == 90
    # a newborn beside a track that goes on looking as it did (a fragment) takes nothing
    maps, s = run_stitcher(frames(1.55, 90.0))
    assert s.takeovers == 0 and all(m[1] == 1 for m in maps)
    # Regression (corner seed 519, 4.5 s): the old track had left him more than 3 s before he was
    # found again; in those 3 s it came no nearer than 1.1 m (1.75 m there) to where he was born.
    maps, s = run_stitcher(frames(1.9, 40.0, born=90))
    assert s.takeovers == 1 and maps[100] == {1: None, 2: 2, 3: 1}
    maps, s = run_stitcher(frames(1.9, 40.0, born=90), TrackerConfig(offline=True, offline_takeover_m=1.0))
    assert s.takeovers == 0  # the test can fail: within a metre there is no candidate


def ghost_frames(host_lost_s, apart_at=None, n=200):
    """Corner seed 551 (14.5-28 s): track 1 goes to ground beside a taller team-mate (track 2) at
    frame 50 and rides on his upper body (a ghost); the fallen player gets track 3 at frame 60. At
    frame 100 the ghost moves on to a third player's side (track 4); at frame 120 it takes his body:
    track 4 goes undetected for `host_lost_s` (reported lost for 0.7 s, then not at all) while
    track 1 goes on detected where he is. With `apart_at`, the ghost walks off clear of everyone
    from that frame instead, for 2 s, and then stands beside the team-mate again."""
    out = []
    for k in range(n):
        me, mate, host = (0.02 * k, 0.0), (0.02 * k, 0.9), (0.02 * k, 2.2)
        row = [state(2, mate, 1.95, LIGHT, head=40.0)]
        if k < 50:
            row.append(state(1, me, 1.55, LIGHT, head=90.0))
        elif apart_at is not None and k >= apart_at:  # clear for 2 s, then beside the team-mate again
            row.append(state(1, (mate[0], 4.0 if k < apart_at + 20 else mate[1] + 0.5), 1.8, DARK, head=60.0))
        elif k < 100:
            row.append(state(1, (mate[0], mate[1] + 0.3), 1.9, LIGHT, head=40.0))
        else:
            row.append(state(1, (host[0], host[1] + (0.3 if k < 120 else 0.0)), 1.8, DARK, head=60.0, n=8))
        if k >= 60:
            row.append(state(3, (me[0], me[1] + 0.1), 1.55, LIGHT, head=90.0))
        lost = 120 <= k < 120 + host_lost_s * 10
        if not lost or k < 127:
            row.append(state(4, host, 1.8, DARK, head=60.0, life=LOST if lost else CONFIRMED))
        out.append(row)
    return out


def test_offline_pass_withholds_a_ghost_until_it_stands_clear():
    # the old track (now id 3) walks off clear of everyone at frame 140: shown where it stands
    # clear, and, a ghost no more 0.5 s on, in contact again too
    maps, s = run_stitcher(ghost_frames(0.0, apart_at=140))
    assert s.takeovers == 1 and s.handovers == 0
    assert all(m[1] is None for m in maps[60:140])
    assert all(m[1] == 3 for m in maps[140:])
    assert all(m[4] == 4 for m in maps if 4 in m)


def test_offline_pass_hands_a_ghost_the_body_it_took():
    # Regression (corner seed 551, 22.4 s): the ghost (track 1, id 3 since the takeover) took a
    # third player's body from his track (4), which was lost for 3 s and found again elsewhere. From
    # there the ghost's track is his (id 4), and track 4's lost frames are the ghost's (withheld).
    maps, s = run_stitcher(ghost_frames(3.0))
    assert s.takeovers == 1 and s.handovers == 1
    assert all(m[1] is None for m in maps[60:120]) and all(m[4] == 4 for m in maps[:120])
    assert all(m[1] == 4 for m in maps[120:])
    assert all(m[4] is None for m in maps[120:127])
    # a host track undetected for less than HANDOVER_S keeps its player: the ghost stays withheld
    maps, s = run_stitcher(ghost_frames(0.5))
    assert s.handovers == 0 and all(m[1] is None for m in maps[60:]) and all(m[4] == 4 for m in maps)


def test_offline_pass_forgets_a_ghost_gone_from_its_history():
    # memory does not grow with the log: a ghost no longer reported leaves the pass's state once
    # its last frame is older than offline_history_s
    frames = ghost_frames(0.0)
    frames += [[state(2, (4.0 + 0.02 * k, 0.9), 1.95, LIGHT, head=40.0)] for k in range(350)]
    s = Stitcher(TrackerConfig(offline=True))
    for k, tracks in enumerate(frames):
        s.push(k * STEP_NS, tracks, k)
        if k == 199:
            assert set(s._ghosts) == {1}
    assert s._ghosts == {} and len(s._frames) <= 30 * 10 + 2


def test_offline_pass_decides_a_contact_longer_than_its_lag():
    # Regression (basketball seed 505, 40-53 s): a post-up, two opponents 0.5 m apart for 15 s,
    # longer than the 12 s the output is held. Its start was given out before it ended, and the
    # spell was decided again each time the held part's first frame moved on, on looks from
    # inside the contact: never decided. The looks from before it are kept now: the ids are
    # exchanged from the first frame still held.
    frames = []
    for k in range(300):
        gap = float(np.clip(0.5 + 0.25 * max(40 - k, k - 190, 0), 0.5, 3.0))
        ids = (1, 2) if k < 100 else (2, 1)
        frames.append([state(ids[0], (-gap / 2, 0.0), 1.70, LIGHT), state(ids[1], (gap / 2, 0.0), 1.90, DARK)])
    maps, s = run_stitcher(frames)
    assert s.swaps == 1
    right = [{m[t.track_id]: t.intensity for t in tracks} == {1: LIGHT, 2: DARK} for m, tracks in zip(maps, frames)]
    wrong = [k for k, r in enumerate(right) if not r]
    assert wrong == list(range(100, 100 + len(wrong))) and len(wrong) < 10  # those given out by then


def test_offline_pass_lets_a_team_mates_kit_drift():
    # Regression (corner seed 551, 24.5-25.6 s): two team-mates, 1.77 and 1.60 m tall, kept
    # their tracks through a contact, but one's kit median moved from 4.97 to 4.60 (log) between
    # the windows, the other's from 4.79 to 4.95. At a kit sigma of 0.08 that outweighed both
    # statures and heads and exchanged them; a 0.37 step is a same-player drift at the tail that
    # tools/look_drift.py measures (99th percentile 0.25).
    looks = {1: ((4.79, 4.68, 1.77), (4.95, 4.77, 1.75)), 2: ((4.97, 4.51, 1.60), (4.60, 4.56, 1.65))}
    frames = []
    for k in range(110):
        x = abs(k - 50) * 0.05
        row = []
        for tid, y in ((1, 0.2), (2, -0.2)):
            kit, head, top = looks[tid][k >= 50]
            row.append(state(tid, (x if tid == 2 else -x, y), top, float(np.exp(kit)), head=float(np.exp(head))))
        frames.append(row)
    maps, s = run_stitcher(frames)
    assert s.swaps == 0 and all(m == {1: 1, 2: 2} for m in maps)
    maps, s = run_stitcher(frames, TrackerConfig(offline=True, offline_intensity_sigma=0.08))
    assert s.swaps == 1  # the test can fail: at the old sigma the drift exchanges them


def test_look_drift_steps_between_windows():
    # tools/look_drift.py: one player's looks over three 3 s windows at 10 Hz; the kit median
    # steps 0.1 then 0.3, the head is seen twice in the middle window (no median there), the top
    # is constant.
    from conftest import load_tool

    tool = load_tool("look_drift")
    kit = np.repeat([0.0, 0.1, 0.4], 30)
    head = np.where(np.arange(90) // 30 == 1, np.nan, 1.0)
    head[[40, 41]] = 5.0
    samples = [(100.0 + 0.1 * k, np.array([kit[k], head[k], 1.8])) for k in range(90)]
    steps = tool.window_steps(samples, 3.0)
    assert steps.shape == (2, 3)
    assert np.allclose(steps[:, 0], [0.1, 0.3]) and np.isnan(steps[:, 1]).all() and np.allclose(steps[:, 2], 0.0)


def test_offline_pass_makes_no_exchange_that_fits_badly():
    # A light and a dark player meet; out of it come a dark track 0.6 m taller than the light one
    # and a light one of a paler kit: the exchange fits far better than keeping, but still badly
    # (a chi-square of 24): a third player was in it, and nothing is exchanged.
    frames = []
    for k in range(110):
        x = abs(k - 50) * 0.05
        after = k >= 50
        frames.append([state(1, (-x, 0.2), 2.5 if after else 1.9, DARK if after else LIGHT),
                       state(2, (x, -0.2), 1.7 if after else 1.9, 0.8 * LIGHT if after else DARK)])
    maps, s = run_stitcher(frames)
    assert s.swaps == 0
    maps, s = run_stitcher(frames, TrackerConfig(offline=True, offline_swap_fit=1e9))
    assert s.swaps == 1  # the test can fail: without the bound the exchange is made


def test_offline_pass_stitches_a_broken_track():
    # A dark player (id 3) unseen for 2.5 s, past the tracker's max_lost_s, comes back as id 7 where
    # he could have run; a light player (id 8) starts at the same time far away.
    frames = []
    for k in range(140):
        xy = (0.3 * k * 0.1 * 10 / 10, 0.0)
        row = [state(5, (-20.0, 5.0), 1.75, LIGHT)]
        if k < 40:
            row.append(state(3, xy, 1.85, DARK))
        elif k >= 65:
            row += [state(7, xy, 1.85, DARK), state(8, (25.0, -10.0), 1.6, LIGHT)]
        frames.append(row)
    maps, s = run_stitcher(frames)
    assert s.links == 1
    assert all(m.get(7, 3) == 3 and m.get(8, 8) == 8 for m in maps)
    maps, s = run_stitcher(frames, TrackerConfig(offline=True, offline_link_max_s=2.0))  # the gap is 2.5 s
    assert s.links == 0


def test_relabel_reorders_rows_and_points():
    from sportcap.records import FrameResult

    fr = FrameResult(0, 0, np.zeros((3, 3), np.float32), np.array([1, 2, -1], np.int32), np.array([1, 2]),
                     np.array([[0.0, 0, 1.8], [5.0, 0, 1.7]]), np.zeros((2, 2)), np.ones((2, 3)), np.array([10, 20]),
                     np.array([0.9, 0.8]))
    out, pts = relabel(fr, {1: np.ones((1, 5))}, {1: 9, 2: 2})
    assert out.track_ids.tolist() == [2, 9] and out.n_points.tolist() == [20, 10]
    assert out.point_track.tolist() == [9, 2, -1] and list(pts) == [9]
    assert relabel(fr, None, {1: 1, 2: 2})[0] is fr
    # a ghost's row (None) is dropped, and its points belong to no track
    out, pts = relabel(fr, {1: np.ones((1, 5)), 2: np.ones((2, 5))}, {1: 9, 2: None})
    assert out.track_ids.tolist() == [9] and out.n_points.tolist() == [10] and out.position[0, 0] == 0.0
    assert out.point_track.tolist() == [9, -1, -1] and list(pts) == [9]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from sportcap.sim.session import SimConfig, simulate

    out = tmp_path_factory.mktemp("offline")
    simulate(SimConfig(venue="basketball", sensors="basketball-2x-os1-64", scenario="screens", players=6,
                       duration_s=3.0, seed=31), out, progress=False)
    return out


def test_process_offline_writes_the_same_frames(session, tmp_path):
    runs = {}
    for name, extra in (("online", []), ("offline", ["--offline"])):
        r = subprocess.run([sys.executable, "-m", "sportcap.cli", "process", str(session / "session.mcap"), "--out",
                            str(tmp_path / name), "--no-pose", "--quiet", "--venue", "basketball", *extra],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        runs[name] = json.loads((tmp_path / name / "summary.json").read_text())
        runs[name + "_rows"] = (tmp_path / name / "tracks.csv").read_text().splitlines()
    offline = runs["offline"]["offline"]
    assert runs["online"]["offline"] is None and set(offline) == {"swaps", "takeovers", "handovers", "links", "withheld"}
    assert runs["offline"]["frames"] == runs["online"]["frames"]
    # every frame's tracks written, renamed at most, but for the ghosts' frames withheld
    assert len(runs["offline_rows"]) == len(runs["online_rows"]) - offline["withheld"]


def test_glued_tracks_finds_runs_closer_than_two_bodies():
    # tools/glued_tracks.py: tracks 1 and 2 are 0.2 m apart in frames 10-29 but for a one-frame
    # gap (one run), tracks 1 and 3 0.2 m apart in frames 40-44 only (too short), track 4 always
    # 0.5 m from track 1 (a post-up: not closer than two bodies).
    from conftest import load_tool

    tool = load_tool("glued_tracks")
    ids, pos = [], []
    for k in range(60):
        near2 = 10 <= k < 30 and k != 20
        near3 = 40 <= k < 45
        ids.append(np.array([1, 2, 3, 4]))
        pos.append(np.array([[0.0, 0.0, 1.8], [0.2 if near2 else 3.0, 0.0, 1.8], [0.0, 0.2 if near3 else 5.0, 1.8],
                             [0.0, -0.5, 1.8]]))
    assert tool.glued_runs(ids, pos, 0.35, 15) == [(1, 2, 10, 29)]
    assert tool.glued_runs(ids, pos, 0.35, 5) == [(1, 2, 10, 29), (1, 3, 40, 44)]
    assert tool.glued_runs(ids, pos, 0.6, 50) == [(1, 4, 0, 59)]
