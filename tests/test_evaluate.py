"""Tracking evaluation: readers, alignment, CLEAR/IDF1 via motmetrics, HOTA as TrackEval, report, CLI."""

import importlib.resources
import json

import numpy as np
import pytest
import torch

from sportcap.evaluate import (
    TrackFormatError,
    TrackSet,
    align,
    evaluate,
    main_eval,
    read,
    summary_json,
    write_report,
)
from sportcap.evaluate.hota import ALPHAS

torch.set_num_threads(1)

TUD = importlib.resources.files("motmetrics") / "data"
SEC = 1_000_000_000


def _points(ids, pos, fps=10.0):
    """(T, N) ids and (T, N, 3) positions (NaN = absent) -> TrackSet."""
    ids, pos = np.asarray(ids), np.asarray(pos, dtype=float)
    present = np.isfinite(pos).all(axis=2)
    return TrackSet(
        timestamps_ns=np.round(np.arange(len(ids)) * SEC / fps).astype(np.int64),
        frame_ids=[ids[t][present[t]].astype(np.int64) for t in range(len(ids))],
        positions=[pos[t][present[t]] for t in range(len(ids))],
        kind="points",
    )


def _players(n=5, frames=100, seed=0):
    """(T, N, 3) positions of n players jogging 4 m apart (never within the 2 m HOTA scale)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None]
    x = 0.15 * t + 4.0 * np.arange(n)[None, :]
    y = 3.0 + 0.5 * np.sin(0.1 * t + np.arange(n)[None, :])
    return np.stack([x, y, np.full_like(x, 1.0)], axis=2) + rng.normal(0, 0.01, (frames, n, 3))


# --- reference values -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "seq, mota, idf1, fp, fn, ids, hota",
    [
        ("TUD-Campus", 0.526462, 0.557659, 13, 150, 7, 0.391397),
        ("TUD-Stadtmitte", 0.564014, 0.644619, 45, 452, 7, 0.397849),
    ],
)
def test_tud_reference_values(seq, mota, idf1, fp, fn, ids, hota):
    # motmetrics' own test values and TrackEval's HOTA, IoU 0.5
    gt = read(TUD / seq / "gt.txt", kind="boxes")
    pred = read(TUD / seq / "test.txt")
    assert pred.kind == "boxes"
    r = evaluate(gt, pred, iou_threshold=0.5)
    assert r["mota"] == pytest.approx(mota, abs=1e-4)
    assert r["idf1"] == pytest.approx(idf1, abs=1e-4)
    assert r["hota"] == pytest.approx(hota, abs=1e-4)
    assert (r["num_false_positives"], r["num_misses"], r["num_switches"]) == (fp, fn, ids)
    assert r["hota"] == pytest.approx(np.sqrt(np.array(r["hota_alpha"]["DetA"]) * r["hota_alpha"]["AssA"]).mean())


def test_mot_kind_inference():
    assert read(TUD / "TUD-Campus" / "gt.txt").kind == "boxes"  # x, y, z all -1
    st = read(TUD / "TUD-Stadtmitte" / "gt.txt")  # carries ground-plane positions
    assert st.kind == "points" and st.positions[0].shape[1] == 3
    assert st.num_frames == 179 and st.timestamps_ns[1] == SEC // 10


# --- synthetic cases --------------------------------------------------------------------------


def test_perfect_tracks_score_one():
    pos = _players()
    gt = _points(np.tile(np.arange(5), (100, 1)), pos)
    pred = _points(np.tile(np.arange(5) + 40, (100, 1)), pos)
    r = evaluate(gt, pred)
    for k in ("mota", "idf1", "hota", "deta", "assa", "loca"):
        assert r[k] == pytest.approx(1.0), k
    assert r["motp"] == pytest.approx(0.0)
    assert (r["num_switches"], r["num_false_positives"], r["num_misses"], r["mostly_tracked"]) == (0, 0, 0, 5)


def test_perfect_boxes_score_one():
    gt = read(TUD / "TUD-Campus" / "gt.txt", kind="boxes")
    r = evaluate(gt, gt)
    assert (r["mota"], r["idf1"], r["hota"], r["deta"], r["assa"]) == pytest.approx((1, 1, 1, 1, 1))


def test_identity_swap_halfway():
    pos = _players()
    gt = _points(np.tile(np.arange(5), (100, 1)), pos)
    ids = np.tile(np.arange(5) + 10, (100, 1))
    ids[50:, [0, 1]] = ids[50:, [1, 0]]  # players 0 and 1 swap predicted ids at frame 50
    rng = np.random.default_rng(1)
    pred = _points(ids, pos + rng.normal(0, 0.05, pos.shape))
    r = evaluate(gt, pred)
    assert r["num_switches"] == 2
    assert 0.6 < r["hota"] < 0.9
    assert r["assa"] < r["deta"]
    assert r["mota"] == pytest.approx(1 - 2 / 500)


def test_one_metre_offset_is_on_the_gate():
    gt = _points([[7]], [[[10.0, 5.0, 0.0]]])
    pred = _points([[3]], [[[11.0, 5.0, 0.7]]])  # 1 m away on the ground plane; z does not count
    r = evaluate(gt, pred, gate_m=1.0, hota_scale_m=2.0)
    # the gate is inclusive: d <= gate_m matches
    assert (r["num_misses"], r["num_false_positives"]) == (0, 0)
    assert r["motp"] == pytest.approx(1.0)  # metres, not squared
    assert r["loca0"] == pytest.approx(0.5)  # HOTA similarity 1 - 1 / 2
    assert r["hota_alpha"]["HOTA_TP"] == [1.0] * 10 + [0.0] * 9  # matched for alpha <= 0.5 only
    r = evaluate(gt, pred, gate_m=0.999)
    assert (r["num_misses"], r["num_false_positives"]) == (1, 1)


def test_50fps_ground_truth_against_10fps_prediction():
    pos = _players(frames=100)
    gt = _points(np.tile(np.arange(5), (100, 1)), pos, fps=50)
    sub = pos[::5]
    pred = _points(np.tile(np.arange(5), (20, 1)), sub, fps=10)
    g, p = align(gt, pred)
    np.testing.assert_array_equal(g, np.arange(0, 100, 5))
    np.testing.assert_array_equal(p, np.arange(20))
    # one prediction frame after the ground truth ends: not scored, but counted
    late = TrackSet(np.append(pred.timestamps_ns, 5 * SEC), [*pred.frame_ids, np.arange(1)],
                    [*pred.positions, np.zeros((1, 3))], "points")
    r = evaluate(gt, late)
    # ... and the ground truth at 1.98 s, on the prediction's 10 Hz grid (2.0 s) before its last
    # frame, had no prediction frame: scored as 5 misses
    assert (r["num_frames"], r["num_pred_frames_dropped"], r["num_gt_frames_without_pred"]) == (21, 1, 1)
    assert r["mota"] == pytest.approx(1 - 5 / 105)


def test_frames_the_tracker_left_empty_still_count():
    """Regression: tracks.csv has no rows for a frame with no tracks (a tracker's warm-up); those
    ground-truth frames were silently left out, flattering MOTA."""
    pos = _players(frames=30)
    ids = np.tile(np.arange(5), (30, 1))
    gt = _points(ids, pos, fps=10)
    pred = TrackSet(gt.timestamps_ns[3:], gt.frame_ids[3:], gt.positions[3:], "points")
    r = evaluate(gt, pred)
    assert r["num_frames"] == 30 and r["num_misses"] == 15
    assert r["mota"] == pytest.approx(1 - 15 / 150)


def test_kind_mismatch():
    pos = _players(frames=3)
    with pytest.raises(ValueError, match="boxes"):
        evaluate(_points(np.tile(np.arange(5), (3, 1)), pos), read(TUD / "TUD-Campus" / "test.txt"))


def test_25_players_600_frames_with_switches():
    # A size check, not a timing: speed is measured by benchmarks, not asserted in tests.
    rng = np.random.default_rng(0)
    pos = np.cumsum(rng.normal(0, 0.3, (600, 25, 3)), axis=0) + rng.uniform(-40, 40, (1, 25, 3))
    gt = _points(np.tile(np.arange(25), (600, 1)), pos)
    ids = np.array([np.arange(25) + 100 + (t // 50) * (np.arange(25) % 3 == 0) for t in range(600)])
    pred = _points(ids, pos + rng.normal(0, 0.2, pos.shape))
    r = evaluate(gt, pred)
    assert r["num_frames"] == 600 and r["num_switches"] > 0


# --- readers ----------------------------------------------------------------------------------


def test_tracks_csv(tmp_path):
    f = tmp_path / "tracks.csv"
    f.write_text(
        "frame,timestamp_ns,track_id,x,y,z,vx,team\n"
        "0,1700000000000000001,4,1.0,2.0,0.9,0,a\n"
        "0,1700000000000000001,2,3.0,4.0,0.9,0,b\n"
        "1,1700000000100000001,4,1.1,2.0,0.9,0,a\n"
    )
    ts = read(f)
    assert ts.kind == "points" and ts.timestamps_ns.dtype == np.int64
    np.testing.assert_array_equal(ts.timestamps_ns, [1700000000000000001, 1700000000100000001])  # no float rounding
    np.testing.assert_array_equal(ts.frame_ids[0], [2, 4])
    np.testing.assert_allclose(ts.positions[0], [[3, 4, 0.9], [1, 2, 0.9]])


def test_worldpose_npz_with_joints(tmp_path):
    joints = np.full((2, 4, 24, 3), np.nan)
    joints[0, :, :, :] = 1.0
    joints[1, 2:, 0] = [5.0, 6.0, 0.9]
    f = tmp_path / "seq.npz"
    np.savez(f, betas=np.zeros((2, 10)), transl=np.zeros((2, 4, 3)), joints=joints)
    ts = read(f)
    np.testing.assert_array_equal(ts.timestamps_ns, np.arange(4) * (SEC // 50))  # 50 fps by default
    assert [list(i) for i in ts.frame_ids] == [[0], [0], [0, 1], [0, 1]]
    np.testing.assert_allclose(ts.positions[3][1], [5.0, 6.0, 0.9])


def test_worldpose_npz_pelvis_from_body_model(tmp_path, body):
    from dataclasses import replace

    from sportcap.body import asset
    from sportcap.body.model import load_body_model

    # a model whose pelvis sits 0.2 m above the origin, like SMPL's (the default asset's is at it)
    raised = tmp_path / "raised.npz"
    asset.write(raised, replace(body.data, v_template=body.data.v_template + [0.0, 0.2, 0.0]))
    rng = np.random.default_rng(3)
    betas = rng.normal(0, 1, (2, 10))
    transl = rng.normal(0, 5, (2, 3, 3))
    orient = rng.normal(0, 1, (2, 3, 3))
    transl[1, 0] = np.nan
    f = tmp_path / "seq.npz"
    np.savez(f, betas=betas, global_orients=orient, body_poses=np.zeros((2, 3, 69)), transl=transl,
             timestamps_ns=np.array([0, 20, 40]) * 1_000_000)
    for model_path, model in ((None, body), (raised, load_body_model(raised))):
        ts = read(f, body_model=model_path)
        assert [list(i) for i in ts.frame_ids] == [[0], [0, 1], [0, 1]]
        # the posed model's pelvis is J0(betas) + transl whatever the root rotation
        with torch.no_grad():
            out = model(global_orient=torch.as_tensor(orient[:, 2], dtype=torch.float32),
                        betas=torch.as_tensor(betas, dtype=torch.float32),
                        transl=torch.as_tensor(transl[:, 2], dtype=torch.float32))
        np.testing.assert_allclose(ts.positions[2], out.joints[:, 0].numpy(), atol=1e-4)
    np.testing.assert_allclose(ts.positions[2] - transl[:, 2], [[0, 0.2, 0]] * 2, atol=0.01)  # not transl itself


MOT_OK = "1,1,10,20,30,40,1,-1,-1,-1\n"


@pytest.mark.parametrize(
    "name, content, problem",
    [
        ("cols.txt", MOT_OK + "2,1,10,20,30,40,1\n", ":2: 7 columns"),
        ("text.txt", MOT_OK + MOT_OK.replace("1,1,10", "2,1,ten"), ":2: non-numeric value 'ten'"),
        ("text1.txt", MOT_OK.replace("1,1,10", "1,1,ten"), ":1: non-numeric, neither a MOTChallenge row"),
        ("nan.txt", MOT_OK + "2,1,10,20,nan,40,1,-1,-1,-1\n", ":2: NaN"),
        ("frame.txt", "0,1,10,20,30,40,1,-1,-1,-1\n", ":1: frame 0"),
        ("dup.txt", MOT_OK + MOT_OK, ":2: id 1 appears twice"),
        ("empty.txt", "\n", "no tracks"),
        ("hdr.csv", "frame,timestamp_ns,track_id,x,y\n", ":1: tracks.csv header lacks z"),
        ("back.csv", "\nframe,timestamp_ns,track_id,x,y,z\n1,200,1,0,0,0\n2,100,1,0,0,0\n", ":4: timestamp 100 ns is before"),
        ("same.csv", "frame,timestamp_ns,track_id,x,y,z\n1,200,1,0,0,0\n2,200,1,0,0,0\n", ":3: frame 2 has the same timestamp"),
        ("int.csv", "frame,timestamp_ns,track_id,x,y,z\n1,2.5e9,1,0,0,0\n", ":2: timestamp_ns '2.5e9'"),
        ("short.csv", "frame,timestamp_ns,track_id,x,y,z\n1,2,1,0,0\n", ":2: 5 columns"),
        ("nanrow.csv", "frame,timestamp_ns,track_id,x,y,z\n1,2,1,0,nan,0\n", ":2: NaN"),
    ],
)
def test_bad_text_files(tmp_path, name, content, problem):
    f = tmp_path / name
    f.write_text(content)
    with pytest.raises(TrackFormatError) as e:
        read(f)
    assert str(f) in str(e.value) and problem in str(e.value) and "\n" not in str(e.value)


def test_bad_npz_files(tmp_path):
    cases = {
        "nokeys.npz": dict(betas=np.zeros((1, 10))),
        "back.npz": dict(joints=np.zeros((1, 3, 24, 3)), timestamps_ns=np.array([0, 20, 10])),
        "shape.npz": dict(joints=np.zeros((1, 3, 3))),
    }
    for name, arrays in cases.items():
        np.savez(tmp_path / name, **arrays)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    for name, problem in [("nokeys.npz", "missing transl"), ("back.npz", "do not increase at frame 2"),
                          ("shape.npz", "joints has shape"), ("junk.npz", "not a readable .npz"), ("none.npz", "no such file")]:
        with pytest.raises(TrackFormatError, match=problem) as e:
            read(tmp_path / name)
        assert str(tmp_path / name) in str(e.value)


def test_points_requested_from_2d_file():
    with pytest.raises(TrackFormatError, match="no x, y, z"):
        read(TUD / "TUD-Campus" / "test.txt", kind="points")


# --- report and CLI ---------------------------------------------------------------------------


def test_report_and_summary(tmp_path):
    gt = read(TUD / "TUD-Campus" / "gt.txt", kind="boxes")
    pred = read(TUD / "TUD-Campus" / "test.txt")
    r = evaluate(gt, pred)
    out = tmp_path / "rep" / "campus.md"
    written = write_report(r, gt, pred, out)
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == sorted(p.name for p in written) == [
        "campus.md", "campus_frames.png", "campus_hota.png", "campus_tracks.png"]  # no temporary files left
    for p in written[:-1]:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = out.read_text()
    assert "| MOTA | 0.5265 |" in md and "(campus_tracks.png)" in md
    s = summary_json(r)
    for k in ("mota", "idf1", "hota", "deta", "assa", "locA", "motp", "num_switches", "num_false_positives",
              "num_misses", "mostly_tracked", "mostly_lost", "num_frames"):
        assert k in s
    assert json.loads(json.dumps(s, allow_nan=False))["num_misses"] == 150


def test_cli(tmp_path, capsys):
    seq = TUD / "TUD-Stadtmitte"
    # the ground truth holds 3D positions too; it is read as boxes, like the prediction
    assert main_eval(["--gt", str(seq / "gt.txt"), "--pred", str(seq / "test.txt"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["hota"] == pytest.approx(0.397849, abs=1e-4) and s["num_misses"] == 452
    assert main_eval(["--gt", str(seq / "gt.txt"), "--pred", str(seq / "test.txt"), "--out", str(tmp_path / "r.md")]) == 0
    assert "MOTA" in capsys.readouterr().out and (tmp_path / "r_tracks.png").is_file()
    bad = tmp_path / "bad.txt"
    bad.write_text("1,2,3\n")
    assert main_eval(["--gt", str(seq / "gt.txt"), "--pred", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err


def test_alphas_are_trackevals():
    assert ALPHAS.size == 19 and ALPHAS[0] == pytest.approx(0.05) and ALPHAS[-1] == pytest.approx(0.95)
