"""Sparkle's training data, augmentation, trainer and checkpoints."""

import numpy as np
import pytest
import torch

from sportcap.body.model import load_body_model
from sportcap.config import ConfigError
from sportcap.sparkle import checkpoint, data
from sportcap.sparkle.points import farthest_point_sample, normalise, view_azimuth, yaw_matrix
from sportcap.sparkle.train import TrainConfig, train

TINY = """
kind: {kind}
model: {model}
data: {{window: 3, max_points: 64, distance_m: [6.0, 12.0], sensors: [os1-128-1024], max_occluders: 1,
        max_views: 2, train_windows: 4, val_windows: 2, shards: 1}}
train: {{seed: 3, batch: 2, lr: 0.001, steps: {steps}, val_every: 2, checkpoint_every: 2, warmup: 1}}
"""
SMALL = "{point_width: 16, traj_width: 8, gru_width: 16, head_widths: [16], seg_widths: [16], local_width: 8, anchor_width: 16, heads: 2, ff_width: 16, solver_width: 16}"


def _config(tmp_path, kind="sparkle", steps=3, model=SMALL):
    p = tmp_path / f"{kind}_{steps}.yaml"
    p.write_text(TINY.format(kind=kind, model=model if kind == "sparkle" else "{point_width: 16, gru_width: 8, head_widths: [16]}", steps=steps))
    return TrainConfig.load(p)


def test_fps_picks_spread_points_and_pads_short_rows():
    pts = torch.tensor([[[0.0, 0, 0], [0.01, 0, 0], [1, 0, 0], [0, 1, 0], [0.02, 0, 0]]])
    mask = torch.ones(1, 5, dtype=torch.bool)
    idx, valid = farthest_point_sample(pts, mask, 3)
    assert sorted(idx[0].tolist()) == [0, 2, 3] and valid.all()
    mask[0, 3:] = False
    idx, valid = farthest_point_sample(pts, mask, 4)
    assert valid[0].tolist() == [True, True, True, False]
    assert set(idx[0, :3].tolist()) == {0, 1, 2}


def test_normalise_centres_on_the_ground_and_keeps_height():
    pts = torch.tensor([[[[10.0, 5, 1], [12, 7, 2], [99, 99, 99]]]])
    mask = torch.tensor([[[True, True, False]]])
    n, c = normalise(pts, mask)
    assert torch.allclose(c, torch.tensor([[11.0, 6, 0]]))
    assert torch.allclose(n[0, 0, :2], torch.tensor([[-1.0, -1, 1], [1, 1, 2]])) and (n[0, 0, 2] == 0).all()


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    cfg = data.sample_config({"window": 3, "max_points": 64, "distance_m": [6.0, 12.0], "sensors": ["os1-128-1024"]}, "train", 1)
    return data.build(cfg, 3, tmp_path_factory.mktemp("shard") / "train_0.npz", progress=False)


def test_augmented_windows_keep_smpl_and_joints_consistent(shard):
    """A random yaw must rotate points, joints and global orientation together: posing the body
    from the augmented parameters gives the augmented joints (up to the pelvis position)."""
    w = data.Windows(data.read([shard]), augment=True, drop_max=0.0)
    b = w.batch(np.arange(3), np.random.default_rng(0))
    body = load_body_model()
    B, T = b["joints"].shape[:2]
    out = body(b["global_orient"].reshape(-1, 3), b["body_pose"].reshape(-1, 69), b["betas"].repeat_interleave(T, 0))
    rel = lambda j: j - j[..., :1, :]  # noqa: E731
    err = (rel(out.joints.reshape(B, T, 24, 3)) - rel(b["joints"])).norm(dim=-1)
    assert float(err.max()) < 2e-3
    plain = data.Windows(data.read([shard]), augment=False).batch(np.arange(3))
    assert not torch.allclose(plain["joints"], b["joints"])


def test_view_azimuth_is_the_point_weighted_direction_to_the_sensors():
    pts = torch.tensor([[[[10.0, 0, 1], [10, 1, 1], [10, -1, 1], [0, 10, 1]]]])
    at = torch.tensor([[[[0.0, 0], [0, 0], [0, 0], [0, 20]]]])
    mask = torch.tensor([[[True, True, True, False]]])
    assert torch.allclose(view_azimuth(pts, at, mask), torch.tensor([np.pi]))  # seen from -x
    mask[..., 3] = True  # a fourth point seen from +y: three votes for -x, one for +y
    assert torch.allclose(view_azimuth(pts, at, mask), torch.atan2(torch.tensor([1.0]), torch.tensor([-1 - 20 / 101 ** 0.5])))
    assert float(view_azimuth(pts, at, torch.zeros_like(mask))[0]) == 0.0  # no points: 0


def test_view_aligned_windows_rotate_everything_by_the_view(shard):
    """Aligned windows: rotated by minus the stored view azimuth (exactly without augmentation,
    within the jitter with it), SMPL parameters and joints rotated together."""
    w = data.Windows(data.read([shard]), augment=False)
    plain, aligned = w.batch(np.arange(3)), w.batch(np.arange(3), align=True)
    Rz = yaw_matrix(-torch.from_numpy(w.a["view"][:3]).float())
    assert torch.allclose(aligned["joints"], torch.einsum("bij,btkj->btki", Rz, plain["joints"]), atol=1e-5)
    body = load_body_model()
    jittered = data.Windows(data.read([shard]), augment=True, drop_max=0.0).batch(np.arange(3), np.random.default_rng(0), align=True)
    for b in (aligned, jittered):
        B, T = b["joints"].shape[:2]
        out = body(b["global_orient"].reshape(-1, 3), b["body_pose"].reshape(-1, 69), b["betas"].repeat_interleave(T, 0))
        rel = lambda j: j - j[..., :1, :]  # noqa: E731
        assert float((rel(out.joints.reshape(B, T, 24, 3)) - rel(b["joints"])).norm(dim=-1).max()) < 2e-3
    # the jitter turns each window by at most VIEW_JITTER about the vertical
    d = jittered["joints"][:, 0, :, :2] - jittered["joints"][:, 0, :1, :2]
    e = aligned["joints"][:, 0, :, :2] - aligned["joints"][:, 0, :1, :2]
    turn = torch.atan2(e[..., 0] * d[..., 1] - e[..., 1] * d[..., 0], (e * d).sum(-1))[:, 1:]
    assert float(turn.abs().max()) <= data.VIEW_JITTER + 1e-4 and float(turn.abs().max()) > 1e-3


def test_read_refuses_a_foreign_shard(tmp_path):
    p = tmp_path / "x.npz"
    np.savez(p, points=np.zeros(3))
    with pytest.raises(data.DataError, match="x.npz"):
        data.read([p])


def test_check_names_an_unreadable_shard(tmp_path):
    from sportcap.sim.samples import SampleConfig

    for name, content in (("empty.npz", b""), ("junk.npz", b"not a shard\n" * 10)):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(data.DataError, match=f"{name}: not a readable window shard"):
            data.check(tmp_path / name, SampleConfig(), 1)


def test_a_cache_serves_only_runs_whose_data_section_built_it(tmp_path):
    """Regression: a run whose data section differed from its --data cache trained silently on the
    cache's windows. Now each shard records its settings; train.seed (the batches') may differ,
    data.seed (the simulation's) and any data key may not; a shard from before the record is refused."""
    from sportcap.sparkle.train import ensure_data

    cache = tmp_path / "cache"
    first = ensure_data(_config(tmp_path), cache)
    stamp = {p: p.stat().st_mtime_ns for p in cache.iterdir()}
    other_seed = TrainConfig.load(tmp_path / "sparkle_3.yaml", (("train.seed", "9"),))
    assert ensure_data(other_seed, cache) == first and stamp == {p: p.stat().st_mtime_ns for p in cache.iterdir()}
    for key, value, named in (("data.distance_m", "[6.0, 20.0]", "distance_m"), ("data.seed", "1", "seed"),
                              ("data.train_windows", "6", "windows")):
        with pytest.raises(data.DataError, match=f"train_0.npz: simulated with {named}=.*this run asks for {named}="):
            ensure_data(TrainConfig.load(tmp_path / "sparkle_3.yaml", ((key, value),)), cache)
    old = dict(np.load(cache / "val_0.npz"))
    old["version"] = np.array("sportcap-windows-3")
    del old["recipe"]
    np.savez(cache / "val_0.npz", **old)
    with pytest.raises(data.DataError, match="val_0.npz: not a sportcap-windows-4 shard .version sportcap-windows-3."):
        ensure_data(_config(tmp_path), cache)


def test_editing_a_rig_file_invalidates_the_cache_built_from_it(tmp_path):
    import shutil

    from sportcap.config import find_config
    from sportcap.sparkle.train import ensure_data

    rig = tmp_path / "my-rig.yaml"
    shutil.copy(find_config("sensors", "basketball-2x-os1-64"), rig)
    _config(tmp_path, steps=1)
    over = (("data.sensors", "[os1-128-1024, os1-64-1024]"), ("data.rigs", f"[{{sensors: {rig}, venue: basketball}}]"),
            ("data.rig_train_windows", "1"), ("data.rig_val_windows", "1"))
    cfg = TrainConfig.load(tmp_path / "sparkle_1.yaml", over)
    ensure_data(cfg, tmp_path / "cache")
    ensure_data(cfg, tmp_path / "cache")  # unchanged: reused
    rig.write_text(rig.read_text() + "\n# a pole moved\n")
    with pytest.raises(data.DataError, match="train_rig_0.npz: simulated with sha256 of rig .*my-rig.yaml="):
        ensure_data(cfg, tmp_path / "cache")


def test_a_config_takes_its_base_sections_and_replaces_those_it_names(tmp_path):
    direct, cpu = TrainConfig.load("configs/model/direct.yaml"), TrainConfig.load("configs/model/cpu.yaml")
    assert direct.kind == "direct" and direct.data == cpu.data and direct.train == cpu.train
    assert direct.model == {"point_width": 256, "gru_width": 192, "head_widths": [256, 128]}  # cpu's model keys dropped
    _config(tmp_path, steps=2)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "child.yaml").write_text("base: ../sparkle_2.yaml\ntrain: {steps: 7}\n")
    child = TrainConfig.load(tmp_path / "sub" / "child.yaml")
    assert child.train["steps"] == 7 and child.train["seed"] == 0 and child.data["window"] == 3
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(ConfigError, match="b.yaml: base: a.yaml includes itself"):
        TrainConfig.load(tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text("base: missing.yaml\n")
    with pytest.raises(ConfigError, match="missing.yaml: cannot read"):
        TrainConfig.load(tmp_path / "c.yaml")


def test_config_errors_name_the_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(TINY.format(kind="sparkle", model="{point_widht: 16}", steps=2))
    with pytest.raises(ConfigError, match="point_widht"):
        TrainConfig.load(p)


def test_train_writes_a_loadable_checkpoint_resumes_and_is_deterministic(tmp_path):
    cfg = _config(tmp_path, steps=2)
    a = train(cfg, tmp_path / "a", progress=False)
    model, meta = checkpoint.load(a)
    assert meta["window"] == 3 and meta["steps"] == 2 and np.isfinite(meta["val"]["j_err_l"])
    assert meta["body_model"].startswith("anny==")  # regression: was always "" (the asset has no "name")
    # the same config and seed from scratch: the same weights; resuming to 3 steps = 3 steps straight
    b = train(cfg, tmp_path / "b", data_dir=tmp_path / "a" / "data", progress=False)
    sa, sb = checkpoint.read(a)["state_dict"], checkpoint.read(b)["state_dict"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    longer = _config(tmp_path, steps=3)
    resumed = checkpoint.read(train(longer, tmp_path / "a", progress=False))["state_dict"]
    straight = checkpoint.read(train(longer, tmp_path / "c", data_dir=tmp_path / "a" / "data", progress=False))["state_dict"]
    assert all(torch.allclose(resumed[k], straight[k], atol=1e-6) for k in resumed)


def test_eval_sparkle_scores_models_of_either_input_frame(tmp_path):
    """tools/eval_sparkle.py on a tiny run: the table's rows, --also adding a view-aligned model
    (scored on view-aligned windows), and a bad --also refused by name."""
    import json
    import subprocess
    import sys

    run = train(_config(tmp_path, steps=1), tmp_path / "s", progress=False)
    p = tmp_path / "view.yaml"
    p.write_text(TINY.format(kind="sparkle", model=SMALL, steps=1))
    aligned = train(TrainConfig.load(p, (("model.view_align", "true"),)), tmp_path / "v", data_dir=tmp_path / "s" / "data", progress=False)
    assert checkpoint.load(aligned)[0].cfg.view_align
    cmd = [sys.executable, "tools/eval_sparkle.py", "--sparkle", str(run), "--data", str(tmp_path / "s" / "data"),
           "--max-distance", "45", "--bands", "5,45,300", "--train-check", "2"]
    r = subprocess.run([*cmd, "--by-views", "--by-joint", "--also", f"view-aligned={aligned}", "--json", str(tmp_path / "rows.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "| view-aligned | " in r.stdout and "| Sparkle (ours, cpu model) |" in r.stdout
    assert "| with the mirror pass (test-time average" in r.stdout and "| wrist | " in r.stdout
    assert "| sparkle | held-out, 45-300 m | 0 | n/a |" in r.stdout  # regression: an empty band raised KeyError
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert 0 <= rows[0]["j_err_l_flipped"] <= rows[0]["j_err_l"]
    per = next(x for x in rows if x["row"] == "sparkle per joint")  # the joints' errors average to J Err(L)
    assert abs(sum(v for k, v in per.items() if k.startswith("j_err_l_") and k != "j_err_l_flipped") / 24 - per["j_err_l"]) < 1e-6 * per["j_err_l"]
    assert [x["row"] for x in rows if x["row"].startswith("view-aligned")][:2] == ["view-aligned", "view-aligned: held-out, 5-45 m"]
    by_views = [x for x in rows if x["row"].startswith("sparkle: held-out, ") and "view" in x["row"]]
    assert by_views and sum(x["person_frames"] for x in by_views) == rows[0]["person_frames"]  # the views split the rows within 45 m
    bad = subprocess.run([*cmd, "--also", str(aligned)], capture_output=True, text=True)
    assert bad.returncode == 1 and "expected LABEL=MODEL.pt" in bad.stderr


def test_eval_sparkle_simulates_the_held_out_shard_the_run_trained_beside(tmp_path):
    """--simulate rebuilds val_0.npz from the checkpoint's data settings: the very windows
    `sportcap train` validated on, so docs/measurements.md's table needs no training cache."""
    import subprocess
    import sys

    run = train(_config(tmp_path, steps=1), tmp_path / "s", progress=False)
    cmd = [sys.executable, "tools/eval_sparkle.py", "--sparkle", str(run), "--data", str(tmp_path / "fresh"),
           "--val", "val_0.npz", "--max-distance", "45", "--bands", "5,45", "--train-check", "0", "--simulate"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    ours, theirs = data.read([tmp_path / "fresh" / "val_0.npz"]), data.read([tmp_path / "s" / "data" / "val_0.npz"])
    assert sorted(ours) == sorted(theirs) and all(np.array_equal(ours[k], theirs[k]) for k in ours)
    model, meta = checkpoint.load(run)  # a checkpoint that records no data settings is refused by name
    bare = checkpoint.write(tmp_path / "bare.pt", model, {k: v for k, v in meta.items() if k != "data"})
    r = subprocess.run([*cmd[:3], str(bare), "--data", str(tmp_path / "none"), *cmd[6:]], capture_output=True, text=True)
    assert r.returncode == 1 and "records no data settings" in r.stderr and "val_0.npz" in r.stderr
    assert not (tmp_path / "none" / "val_0.npz").exists()


def test_init_fine_tunes_from_a_checkpoint_carrying_its_step_count(tmp_path):
    a = train(_config(tmp_path, steps=2), tmp_path / "a", progress=False)
    tuned = train(_config(tmp_path, steps=3), tmp_path / "t", data_dir=tmp_path / "a" / "data", progress=False, init=a)
    obj, start = checkpoint.read(tuned), checkpoint.read(a)
    assert obj["meta"]["steps"] == 3 and len(obj["meta"]["history"]) == len(start["meta"]["history"]) + 1
    assert any(not torch.equal(obj["state_dict"][k], start["state_dict"][k]) for k in obj["state_dict"])
    with pytest.raises(ValueError, match="already trained 2 steps"):
        train(_config(tmp_path, steps=2), tmp_path / "u", data_dir=tmp_path / "a" / "data", progress=False, init=a)
    direct = train(_config(tmp_path, kind="direct", steps=1), tmp_path / "d", data_dir=tmp_path / "a" / "data", progress=False)
    with pytest.raises(checkpoint.CheckpointError, match="DirectRegression checkpoint cannot start a sparkle run"):
        train(_config(tmp_path, steps=3), tmp_path / "v", data_dir=tmp_path / "a" / "data", progress=False, init=direct)


def test_rig_windows_get_their_own_shards_and_are_scored_alone(tmp_path):
    """data.rigs with rig_*_windows: train_rig_0 / val_rig_0 beside the random-view shards, both
    trained and validated on; eval_sparkle --val picks one kind of held-out shard."""
    import json
    import subprocess
    import sys

    rig = (("data.sensors", "[os1-128-1024, os1-64-1024]"), ("data.rigs", "[{sensors: basketball-2x-os1-64, venue: basketball}]"),
           ("data.rig_train_windows", "2"), ("data.rig_val_windows", "1"))
    _config(tmp_path, steps=1)
    cfg = TrainConfig.load(tmp_path / "sparkle_1.yaml", rig)
    run = train(cfg, tmp_path / "r", progress=False)
    assert sorted(p.name for p in (tmp_path / "r" / "data").iterdir()) == ["train_0.npz", "train_rig_0.npz", "val_0.npz", "val_rig_0.npz"]
    assert data.read([tmp_path / "r" / "data" / "val_rig_0.npz"])["distance"].max() < 18  # the court's farthest spot is 17.9 m from its nearest sensor
    rows = {}
    for glob in ("val_0.npz", "val_rig_*.npz", "val_*.npz"):
        r = subprocess.run([sys.executable, "tools/eval_sparkle.py", "--sparkle", str(run), "--data", str(tmp_path / "r" / "data"),
                            "--val", glob, "--max-distance", "45", "--bands", "5,45", "--train-check", "0", "--json", str(tmp_path / "x.json")],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        rows[glob] = json.loads((tmp_path / "x.json").read_text())[0]["person_frames"]
    assert rows["val_0.npz"] + rows["val_rig_*.npz"] == rows["val_*.npz"] and rows["val_rig_*.npz"] > 0
    with pytest.raises(ConfigError, match="rigs"):
        TrainConfig.load(tmp_path / "sparkle_1.yaml", (("data.rigs", "[{sensors: basketball-2x-os1-64}]"),))


def test_near_windows_get_their_own_shards_and_leave_older_shards_valid(tmp_path):
    """data.near_m with near_*_windows: train_near_0 / val_near_0, the person within near_m of a
    rig's sensor; a shard simulated before the setting existed (its recipe lacks it) had its
    default, so it still serves the runs that do not ask for it and is refused by those that do."""
    import json
    from dataclasses import replace

    from sportcap.sim.samples import SampleConfig
    from sportcap.sparkle.train import ensure_data

    older = data.recipe(SampleConfig(), 1)
    del older["rig_near_m"]
    np.savez(tmp_path / "older.npz", version=np.array(data.DATA_VERSION), recipe=np.array(json.dumps(older)))
    data.check(tmp_path / "older.npz", SampleConfig(), 1)
    with pytest.raises(data.DataError, match="older.npz: simulated with rig_near_m=0.0, this run asks for rig_near_m=5.0"):
        data.check(tmp_path / "older.npz", replace(SampleConfig(), rig_near_m=5.0), 1)
    near = (("data.sensors", "[os1-128-1024, os1-64-1024]"), ("data.rigs", "[{sensors: basketball-2x-os1-64, venue: basketball}]"),
            ("data.near_m", "4.0"), ("data.near_train_windows", "2"), ("data.near_val_windows", "1"))
    _config(tmp_path, steps=1)
    cfg = TrainConfig.load(tmp_path / "sparkle_1.yaml", near)
    cache = tmp_path / "cache"
    train_paths, val_paths = ensure_data(cfg, cache)
    assert [p.name for p in train_paths] == ["train_0.npz", "train_near_0.npz"] and [p.name for p in val_paths] == ["val_0.npz", "val_near_0.npz"]
    assert data.read(train_paths[1:])["distance"].max() <= 4.0
    with pytest.raises(data.DataError, match="train_near_0.npz: simulated with rig_near_m=4.0, this run asks for rig_near_m=6.0"):
        ensure_data(TrainConfig.load(tmp_path / "sparkle_1.yaml", (*near, ("data.near_m", "6.0"))), cache)
    with pytest.raises(ValueError, match="near windows asked for but near_m is not set"):
        data.sample_config({"rigs": [{"sensors": "basketball-2x-os1-64", "venue": "basketball"}]}, "train", 0, "near")


def test_baseline_trains_on_the_same_cache(tmp_path):
    cfg = _config(tmp_path, kind="direct", steps=2)
    model, meta = checkpoint.load(train(cfg, tmp_path / "d", progress=False))
    assert meta["kind"] == "direct" and type(model).__name__ == "DirectRegression"


def test_checkpoint_errors_name_the_file(tmp_path):
    bad = tmp_path / "junk.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(checkpoint.CheckpointError, match="junk.pt"):
        checkpoint.load(bad)
    with pytest.raises(checkpoint.CheckpointError, match="no such"):
        checkpoint.load(tmp_path / "missing.pt")


def test_config_overrides_are_validated_like_the_file(tmp_path):
    _config(tmp_path)
    p = tmp_path / "sparkle_3.yaml"
    cfg = TrainConfig.load(p, (("model.swing_twist_init", "false"), ("train.steps", "7")))
    assert cfg.model["swing_twist_init"] is False and cfg.train["steps"] == 7
    assert cfg.source.endswith("--set model.swing_twist_init=false --set train.steps=7")  # recorded in the checkpoint
    with pytest.raises(ConfigError, match="model.swing_twist_init: expected true or false"):
        TrainConfig.load(p, (("model.swing_twist_init", "maybe"),))
    with pytest.raises(ConfigError, match="unknown key 'gru_widht'"):
        TrainConfig.load(p, (("model.gru_widht", "8"),))


def test_without_swing_twist_init_the_refinement_starts_from_the_identity(tmp_path):
    # Table 5's "w/o SSS initialisation" row: the same network, trained with R_init = identity.
    _config(tmp_path)
    cfg = TrainConfig.load(tmp_path / "sparkle_3.yaml", (("model.swing_twist_init", "false"),))
    model = cfg.build_model(load_body_model().data)
    pts = torch.randn(1, 3, 20, 3) * 0.3 + torch.tensor([0.0, 0.0, 1.0])
    out = model(pts, torch.ones(1, 3, 20, dtype=torch.bool))
    assert torch.equal(out["R_init"], torch.eye(3).expand(1, 3, 24, 3, 3))
    assert torch.allclose(out["rotations"].transpose(-1, -2) @ out["rotations"], torch.eye(3).expand(1, 3, 24, 3, 3), atol=1e-5)


def test_table5_rows_trained_without_the_offset_or_the_sae_refinement(tmp_path):
    _config(tmp_path)
    pts = torch.randn(1, 3, 20, 3) * 0.3 + torch.tensor([0.0, 0.0, 1.0])
    mask = torch.ones(1, 3, 20, dtype=torch.bool)
    for setting, same in (("model.pst_offset", ("joints", "j_init")), ("model.sae_refine", ("anchors", "a_init"))):
        model = TrainConfig.load(tmp_path / "sparkle_3.yaml", ((setting, "false"),)).build_model(load_body_model().data)
        out = model(pts, mask)
        assert torch.equal(out[same[0]], out[same[1]]), setting
        full = TrainConfig.load(tmp_path / "sparkle_3.yaml").build_model(load_body_model().data)
        full.load_state_dict(model.state_dict())  # same weights: only the switch differs
        assert not torch.allclose(full(pts, mask)[same[0]], out[same[0]]), setting


def test_weights_trained_on_other_anchors_are_refused_or_fine_tuned_onto_these(tmp_path, capsys):
    # Regression: the asset's anchors were regenerated and the old checkpoint still loaded, carrying
    # its own anchor buffers (so the pipeline predicted the old anchors against the new asset).
    a = train(_config(tmp_path, steps=2), tmp_path / "a", progress=False)
    obj = checkpoint.read(a)
    obj["state_dict"]["rest_anchors"] = obj["state_dict"]["rest_anchors"].flip(0)  # another anchor order
    other = tmp_path / "other.pt"
    torch.save(obj, other)
    with pytest.raises(checkpoint.CheckpointError, match=r"other.pt: trained with another body asset \(rest_anchors differ\)"):
        checkpoint.load(other)
    # relearning anchors wants a fresh schedule: 2 more steps from 0 (carried on, 2 would be refused)
    tuned = train(_config(tmp_path, steps=2), tmp_path / "t", data_dir=tmp_path / "a" / "data", progress=False,
                  init=other, restart_schedule=True)
    assert "kept this asset's rest_anchors" in capsys.readouterr().out
    model, meta = checkpoint.load(tuned)  # the fine-tuned weights carry this asset's anchors
    assert torch.equal(model.rest_anchors, checkpoint.load(a)[0].rest_anchors)
    assert meta["steps"] == 2 and len(meta["history"]) == 1
    assert meta["init"]["steps"] == 2 and meta["init"]["restart_schedule"] is True


def test_a_resumed_fine_tune_keeps_its_parent_in_the_meta(tmp_path):
    # Regression: resuming OUT/last.pt of an --init run wrote a checkpoint whose meta had init None.
    parent = train(_config(tmp_path, steps=2), tmp_path / "p", progress=False)
    data_dir = tmp_path / "p" / "data"
    train(_config(tmp_path, steps=2), tmp_path / "f", data_dir=data_dir, progress=False, init=parent, restart_schedule=True)
    _, meta = checkpoint.load(train(_config(tmp_path, steps=3), tmp_path / "f", data_dir=data_dir, progress=False))
    assert meta["steps"] == 3 and meta["total_steps"] == 5  # the parent's 2, then 3 on a fresh schedule
    assert meta["init"] == {"checkpoint": str(parent), "steps": 2, "commit": checkpoint.load(parent)[1]["commit"],
                            "restart_schedule": True, "total_steps": 2}


def test_the_meta_counts_the_weights_steps_over_all_runs(tmp_path):
    # Regression: a fine-tune's meta said only its own steps, so the shipped checkpoint's 49,000
    # were nowhere in it.
    parent = train(_config(tmp_path, steps=2), tmp_path / "p", progress=False)
    assert checkpoint.load(parent)[1]["total_steps"] == 2
    data_dir = tmp_path / "p" / "data"
    carried = train(_config(tmp_path, steps=3), tmp_path / "c", data_dir=data_dir, progress=False, init=parent)
    _, meta = checkpoint.load(carried)
    assert meta["steps"] == 3 and meta["total_steps"] == 3  # carried on: steps 3 includes the parent's 2
    restarted = train(_config(tmp_path, steps=2), tmp_path / "r", data_dir=data_dir, progress=False, init=carried,
                      restart_schedule=True)
    assert checkpoint.load(restarted)[1]["total_steps"] == 5
    obj = checkpoint.read(carried)  # a fine-tune saved before the count was kept: its parents are unknown
    del obj["meta"]["total_steps"]
    old = tmp_path / "old.pt"
    torch.save(obj, old)
    unknown = train(_config(tmp_path, steps=2), tmp_path / "u", data_dir=data_dir, progress=False, init=old,
                    restart_schedule=True)
    assert checkpoint.load(unknown)[1]["total_steps"] is None


def test_weights_saved_with_other_model_settings_are_refused_naming_the_setting(tmp_path):
    # Regression: view-aligned weights fine-tuned with --init under a config without
    # model.view_align=true loaded (no weight changes shape) and were retrained on another input frame.
    parent = train(_config(tmp_path, steps=2), tmp_path / "p", progress=False)
    aligned = _config(tmp_path, steps=2, model=SMALL[:-1] + ", view_align: true}")
    with pytest.raises(checkpoint.CheckpointError, match=r"model.pt: saved with model.view_align=false, this run's config has "
                                                         r"true \(--set model.view_align=false to go on from it\)"):
        train(aligned, tmp_path / "f", data_dir=tmp_path / "p" / "data", progress=False, init=parent, restart_schedule=True)
    with pytest.raises(checkpoint.CheckpointError, match=r"last.pt: saved with model.view_align=false"):  # resuming too
        train(aligned, tmp_path / "p", progress=False)
    assert not (tmp_path / "f" / "model.pt").exists()


def test_an_older_checkpoint_format_is_refused_by_name(tmp_path):
    # Format-1 weights were trained on uncentred frames: loading them would run, wrongly.
    old = tmp_path / "old.pt"
    torch.save({"format": "sportcap-sparkle-1", "kind": "sparkle", "config": {}, "state_dict": {}, "meta": {}}, old)
    with pytest.raises(checkpoint.CheckpointError, match=r"old.pt: made by another sportcap version \(format sportcap-sparkle-1"):
        checkpoint.load(old)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": []}, foreign)
    with pytest.raises(checkpoint.CheckpointError, match="foreign.pt: not a sportcap Sparkle checkpoint"):
        checkpoint.load(foreign)


def test_cli_train_set_and_steps_reach_the_config(tmp_path, monkeypatch, capsys):
    from sportcap import cli
    from sportcap.sparkle import train as train_module

    _config(tmp_path)
    seen = {}
    monkeypatch.setattr(train_module, "train", lambda cfg, *a, **k: seen.setdefault("cfg", cfg))
    args = ["train", "--config", str(tmp_path / "sparkle_3.yaml"), "--out", str(tmp_path / "run")]
    assert cli.main([*args, "--set", "model.swing_twist_init=false", "--steps", "9"]) == 0
    assert seen["cfg"].model["swing_twist_init"] is False and seen["cfg"].train["steps"] == 9
    assert cli.main([*args, "--set", "nokey"]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err
    assert cli.main([*args, "--steps", "0"]) == 1  # validated like the file's train.steps
    assert "train.steps" in capsys.readouterr().err


def test_the_meta_names_the_commit_the_run_started_from(tmp_path, monkeypatch):
    # Regression: the commit was read after the window cache was built (49 minutes for the shipped
    # run), when the tree had moved on, so the meta named a later commit than the code that ran.
    from sportcap.sparkle import train as train_module

    head = ["started"]
    build = train_module.ensure_data

    def slow_build(*args):
        head[0] = "moved on"
        return build(*args)

    monkeypatch.setattr(train_module, "_git_commit", lambda: head[0])
    monkeypatch.setattr(train_module, "ensure_data", slow_build)
    _, meta = checkpoint.load(train(_config(tmp_path, steps=1), tmp_path / "run", progress=False))
    assert meta["commit"] == "started"
