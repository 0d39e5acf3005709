"""Sequences combined as TrackEval and motmetrics combine them, checked against both packages on
TUD-Campus + TUD-Stadtmitte and on simulated sequences; `sportcap eval --manifest` end to end."""

import importlib.resources
import json

import numpy as np
import pytest
from test_eval_pose import T, _bodies
from test_eval_pose import truth as pose_truth  # noqa: F401 - its fixture, under this name

from sportcap.evaluate import align, evaluate, read, summary_json
from sportcap.evaluate.combine import combine
from sportcap.evaluate.mot import frame_matrices
from sportcap.evaluate.tracks_io import TrackSet

TUD = importlib.resources.files("motmetrics") / "data"
SEC = 1_000_000_000


def _frames(gt: TrackSet, pred: TrackSet, gate_m=1.0, hota_scale_m=2.0, iou=0.5):
    """Per scored frame: gt ids, pred ids, CLEAR distances (NaN: no pairing), HOTA similarities,
    exactly as `evaluate` pairs frames."""
    g_idx, p_idx = align(gt, pred)
    width = 3 if gt.kind == "points" else 4
    out = []
    for i, j in zip(g_idx, p_idx):
        pid = pred.frame_ids[j] if j >= 0 else np.zeros(0, np.int64)
        ppos = pred.positions[j] if j >= 0 else np.zeros((0, width))
        d, s = frame_matrices(gt.positions[i], ppos, gt.kind, gate_m, hota_scale_m, iou)
        out.append((gt.frame_ids[i], pid, d, s))
    return out


def _motmetrics_overall(seqs: dict[str, list]) -> dict:
    """motmetrics' own OVERALL row (compute_many with generate_overall) over one accumulator per sequence."""
    import motmetrics as mm

    accs = []
    for frames in seqs.values():
        acc = mm.MOTAccumulator(auto_id=False)
        for k, (g, p, d, _) in enumerate(frames):
            acc.update(g, p, d, frameid=k)
        accs.append(acc)
    metrics = ["mota", "motp", "idf1", "idp", "idr", "precision", "recall", "num_switches", "num_misses",
               "num_false_positives", "mostly_tracked", "num_fragmentations", "num_objects"]
    df = mm.metrics.create().compute_many(accs, names=list(seqs), metrics=metrics, generate_overall=True)
    return df.loc["OVERALL"].to_dict()


def _trackeval_combined(seqs: dict[str, list]) -> dict:
    """TrackEval's HOTA, CLEAR and Identity per sequence on the same similarities, then its own
    `combine_sequences`. TrackEval wants ids numbered 0..n-1 per sequence; CLEAR and Identity
    match at similarity >= 0.5 (IoU 0.5 for boxes; d <= 1 m for points at a 2 m HOTA scale)."""
    trackeval = pytest.importorskip("trackeval")
    metrics = {"HOTA": trackeval.metrics.HOTA(), "CLEAR": trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
               "Identity": trackeval.metrics.Identity({"PRINT_CONFIG": False})}
    per = {m: {} for m in metrics}
    for name, frames in seqs.items():
        gu = np.unique(np.concatenate([f[0] for f in frames]))
        pu = np.unique(np.concatenate([f[1] for f in frames]))
        data = {"num_timesteps": len(frames), "num_gt_ids": len(gu), "num_tracker_ids": len(pu),
                "num_gt_dets": sum(len(f[0]) for f in frames), "num_tracker_dets": sum(len(f[1]) for f in frames),
                "gt_ids": [np.searchsorted(gu, f[0]) for f in frames],
                "tracker_ids": [np.searchsorted(pu, f[1]) for f in frames],
                "similarity_scores": [f[3] for f in frames]}
        for m, metric in metrics.items():
            per[m][name] = metric.eval_sequence(data)
    combined = {m: metric.combine_sequences(per[m]) for m, metric in metrics.items()}
    h = combined["HOTA"]
    return {"hota": h["HOTA"].mean(), "deta": h["DetA"].mean(), "assa": h["AssA"].mean(), "locA": h["LocA"].mean(),
            "mota": combined["CLEAR"]["MOTA"], "idf1": combined["Identity"]["IDF1"],
            "per_sequence_hota": {n: r["HOTA"].mean() for n, r in per["HOTA"].items()}}


def _summaries(pairs: dict[str, tuple[TrackSet, TrackSet]], **kw) -> dict:
    return {n: summary_json(evaluate(g, p, **kw)) for n, (g, p) in pairs.items()}


def test_tud_pair_combines_as_trackeval_and_motmetrics_do():
    pairs = {seq: (read(TUD / seq / "gt.txt", kind="boxes"), read(TUD / seq / "test.txt")) for seq in ("TUD-Campus", "TUD-Stadtmitte")}
    seqs = _summaries(pairs, iou_threshold=0.5)
    ours = combine(seqs)
    frames = {n: _frames(g, p) for n, (g, p) in pairs.items()}
    mm_overall = _motmetrics_overall(frames)
    for key in ("mota", "motp", "idf1", "idp", "idr", "precision", "recall"):
        assert ours[key] == pytest.approx(mm_overall[key], abs=1e-6), key
    for key in ("num_switches", "num_misses", "num_false_positives", "mostly_tracked", "num_fragmentations", "num_objects"):
        assert ours[key] == mm_overall[key], key
    te = _trackeval_combined(frames)
    assert te["per_sequence_hota"] == pytest.approx({"TUD-Campus": 0.391397, "TUD-Stadtmitte": 0.397849}, abs=1e-6)
    for key in ("hota", "deta", "assa", "locA", "mota", "idf1"):
        assert ours[key] == pytest.approx(te[key], abs=1e-6), key
    # not the sequences' mean: HOTA is recomputed from the combined DetA and AssA (0.39996, above both)
    assert abs(ours["hota"] - (seqs["TUD-Campus"]["hota"] + seqs["TUD-Stadtmitte"]["hota"]) / 2) > 1e-3
    assert set(ours) == set(seqs["TUD-Campus"])  # the single-sequence JSON's keys


def _simulated(seed: int, players: int, frames: int) -> tuple[TrackSet, TrackSet]:
    """Players jogging on a pitch, tracked with 15 cm noise, misses, false positives and identity swaps."""
    rng = np.random.default_rng(seed)
    start = rng.uniform([-40, -25], [40, 25], (players, 2))
    heading = rng.uniform(0, 2 * np.pi, players)
    t = np.arange(frames)[:, None] / 10.0
    xy = start[None] + 3.0 * t[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1)[None]
    xy += np.cumsum(rng.normal(0, 0.05, (frames, players, 2)), 0)
    gt_ids, gt_pos, pr_ids, pr_pos = [], [], [], []
    pred_id = np.arange(players) + 100
    for k in range(frames):
        if rng.random() < 0.03:  # two tracks swap identities
            a, b = rng.choice(players, 2, replace=False)
            pred_id[[a, b]] = pred_id[[b, a]]
        if rng.random() < 0.02:  # a track is lost and comes back under a new id
            pred_id[rng.integers(players)] = 1000 + k
        pos = np.column_stack([xy[k], np.ones(players)])
        seen = rng.random(players) > 0.08
        noisy = pos[seen] + np.column_stack([rng.normal(0, 0.15, (seen.sum(), 2)), np.zeros(seen.sum())])
        fp = rng.random() < 0.2
        gt_ids.append(np.arange(players, dtype=np.int64))
        gt_pos.append(pos)
        pr_ids.append(np.concatenate([pred_id[seen], [5000 + k] if fp else []]).astype(np.int64))
        pr_pos.append(np.vstack([noisy, rng.uniform([-40, -25, 1], [40, 25, 1], (int(fp), 3))]))
    stamps = np.arange(frames, dtype=np.int64) * SEC // 10
    return TrackSet(stamps, gt_ids, gt_pos, "points"), TrackSet(stamps.copy(), pr_ids, pr_pos, "points")


def test_simulated_sequences_combine_as_trackeval_and_motmetrics_do():
    pairs = {"a": _simulated(1, 10, 200), "b": _simulated(2, 22, 80), "c": _simulated(3, 4, 300)}
    ours = combine(_summaries(pairs))
    frames = {n: _frames(g, p) for n, (g, p) in pairs.items()}
    mm_overall = _motmetrics_overall(frames)
    for key in ("mota", "motp", "idf1", "idp", "idr", "precision", "recall"):
        assert ours[key] == pytest.approx(mm_overall[key], abs=1e-4), key
    te = _trackeval_combined(frames)
    for key in ("hota", "deta", "assa", "locA", "mota", "idf1"):
        assert ours[key] == pytest.approx(te[key], abs=1e-4), key
    assert 0.3 < ours["hota"] < 0.95 and ours["num_switches"] > 0


def test_one_sequence_combines_to_itself_and_settings_must_agree():
    gt, pred = _simulated(4, 6, 60)
    one = summary_json(evaluate(gt, pred))
    alone = combine({"x": one})
    for key, value in one.items():
        if isinstance(value, float):
            assert alone[key] == pytest.approx(value, abs=1e-12), key
        elif not isinstance(value, (list, dict)):
            assert alone[key] == value, key
    with pytest.raises(ValueError, match="different gate_m"):
        combine({"x": one, "y": summary_json(evaluate(gt, pred, gate_m=0.5))})


def _write_csv(path, ts: TrackSet):
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = ["frame,timestamp_ns,track_id,x,y,z"]
    for k, (t, ids, pos) in enumerate(zip(ts.timestamps_ns, ts.frame_ids, ts.positions)):
        rows += [f"{k},{t},{i},{float(p[0])!r},{float(p[1])!r},{float(p[2])!r}" for i, p in zip(ids, pos)]
    path.write_text("\n".join(rows) + "\n")


def test_eval_manifest_scores_each_sequence_combines_them_and_writes_the_benchmark(tmp_path, capsys):
    from sportcap.cli import main

    pairs = {"a": _simulated(5, 8, 120), "b": _simulated(6, 14, 60)}
    for name, (gt, pred) in pairs.items():
        _write_csv(tmp_path / "gt" / f"{name}.csv", gt)
        _write_csv(tmp_path / "results" / name / "tracks.csv", pred)
    lines = [f"  - {{name: {n}, log: {n}.mcap, gt: gt/{n}.csv}}" for n in pairs]
    manifest = tmp_path / "m.yaml"  # the logs themselves are not needed to score their results
    manifest.write_text("logs:\n" + "\n".join(lines + ["  - {name: c, log: c.mcap}"]) + "\n")
    code = main(["eval", "--manifest", str(manifest), "--results", str(tmp_path / "results"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    doc = json.loads(out)
    expected = {n: summary_json(evaluate(read(tmp_path / "gt" / f"{n}.csv"), read(tmp_path / "results" / n / "tracks.csv")))
                for n in pairs}
    assert doc["sequences"] == json.loads(json.dumps(expected))  # each as `sportcap eval --gt --pred --json` gives it
    assert doc["combined"] == json.loads(json.dumps(combine(expected)))
    assert doc["not_scored"] == {"c": "no ground truth (gt) in the manifest"}
    bench = tmp_path / "results" / "benchmark"
    rows = (bench / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("sequence,hota,deta,assa") and [r.split(",")[0] for r in rows[1:]] == ["a", "b", "COMBINED"]
    assert float(rows[3].split(",")[1]) == pytest.approx(doc["combined"]["hota"])
    assert json.loads((bench / "metrics.json").read_text())["combined"] == doc["combined"]
    md, page = (bench / "report.md").read_text(), (bench / "report.html").read_text()
    for text in (md, page):
        assert "COMBINED" in text and "within 1 m" in text and "Code version: sportcap" in text and "MOTA lost" in text
    assert (bench / "report_hota.png").stat().st_size > 0 and "report_hota.png" in md
    assert page.count('src="data:image/png;base64,') == 2 and 'src="report' not in page  # self-contained

    # a sequence whose results are missing is named, the others still scored, exit 1
    (tmp_path / "results" / "b" / "tracks.csv").unlink()
    code = main(["eval", "--manifest", str(manifest), "--results", str(tmp_path / "results")])
    out, err = capsys.readouterr()
    assert code == 1 and "b: " in err and "tracks.csv: no such file" in err
    assert out.splitlines()[1].startswith("a ") and out.splitlines()[2].startswith("COMBINED")


def test_eval_needs_one_sequence_or_a_manifest(capsys):
    from sportcap.cli import main

    with pytest.raises(SystemExit):
        main(["eval", "--gt", "x", "--manifest", "m.yaml", "--results", "r"])
    assert "give --gt and --pred, or --manifest and --results" in capsys.readouterr().err


def test_eval_pose_manifest_combines_by_player_frames(pose_truth, tmp_path, capsys):  # noqa: F811
    """Two sequences of the same three players: one exact, one 100 mm off over fewer frames; the
    combination is the player-frame weighted mean, each sequence what eval-pose gives alone."""
    from sportcap.cli import main

    folder, gt = pose_truth
    (tmp_path / "results").mkdir()
    _bodies(tmp_path / "results" / "exact", gt)
    _bodies(tmp_path / "results" / "offset", gt, offset=(0.06, -0.08, 0.0), drop_frames=range(10))
    (tmp_path / "m.yaml").write_text(f"logs:\n  - {{name: exact, log: x.mcap, gt: {folder}/gt.npz}}\n"
                                     f"  - {{name: offset, log: y.mcap, gt: {folder}/gt.npz}}\n")
    code = main(["eval-pose", "--manifest", str(tmp_path / "m.yaml"), "--results", str(tmp_path / "results"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    doc = json.loads(out)
    assert main(["eval-pose", "--gt", str(folder / "gt.npz"), "--pred", str(tmp_path / "results" / "offset"), "--json"]) == 0
    assert doc["sequences"]["offset"] == json.loads(capsys.readouterr().out)
    n = {k: doc["sequences"][k]["player_frames"] for k in ("exact", "offset")}
    assert n == {"exact": 3 * T, "offset": 3 * (T - 10)} and doc["combined"]["player_frames"] == sum(n.values())
    g = {k: doc["sequences"][k]["all"]["j_err_g"] for k in n}
    assert doc["combined"]["all"]["j_err_g"] == pytest.approx((g["exact"] * n["exact"] + g["offset"] * n["offset"]) / sum(n.values()), abs=0.01)
    assert doc["combined"]["players"] == 6 and doc["combined"]["matches"] is None
    rows = (tmp_path / "results" / "benchmark" / "pose_metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["exact", "offset", "COMBINED"]
