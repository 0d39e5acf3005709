"""Sparkle training samples streamed from the simulator."""

import numpy as np
import torch

from sportcap.motion import library
from sportcap.sim.samples import BACKGROUND, PersonWindows, SampleConfig, split_of
from sportcap.sparkle.points import view_azimuth


def _take(ds, n):
    it = iter(ds)
    return [next(it) for _ in range(n)]


def test_samples_are_consistent():
    ds = PersonWindows(SampleConfig(seed=1, window=4))
    for s in _take(ds, 6):
        T = 4
        assert s["points"].shape == (T, 512, 3) and s["joints"].shape == (T, 24, 3) and s["anchors"].shape == (T, 32, 3)
        m = s["mask"]
        on = m & (s["part"] < BACKGROUND)
        assert ((s["part"] >= 0) & (s["part"] <= BACKGROUND)).all()
        assert (s["anchor"][on] >= 0).all() and (s["anchor"][on] < 32).all() and (s["anchor"][~on] == -1).all()
        assert 5.0 <= float(s["distance"]) <= 60.0
        if on.sum() >= 30:  # (a few points can all lie mid-thigh, 0.4 m from the hip joint they follow)
            # a point labelled with part j is near that part of the person: within 0.8 m of joint j
            t, i = torch.nonzero(on, as_tuple=True)
            d = (s["points"][t, i] - s["joints"][t, s["part"][t, i]]).norm(dim=-1)
            assert float(d.median()) < 0.3 and float(d.max()) < 0.8
        assert not s["points"][~m].any()  # padding is zero
        assert torch.isfinite(s["points"]).all() and torch.isfinite(s["body_pose"]).all()


def test_more_views_see_more_of_the_person():
    kw = dict(seed=2, window=2, max_occluders=0, distance_m=(20.0, 20.0), sensors=("os1-64-1024",))
    one = _take(PersonWindows(SampleConfig(max_views=1, **kw)), 4)
    three = [s for s in _take(PersonWindows(SampleConfig(max_views=3, **kw)), 12) if int(s["views"]) == 3]
    assert three and all(int(s["views"]) == 1 for s in one)
    on = lambda s: int((s["mask"] & (s["part"] < BACKGROUND)).sum())  # noqa: E731
    assert np.mean([on(s) for s in three]) > 1.5 * np.mean([on(s) for s in one])
    # every point knows the sensor that saw it: the first view stands at the origin
    for s in one:
        assert not s["sensor_xy"][s["mask"]].any()
        pelvis = s["joints"][:, 0, :2].mean(0).numpy()
        view = float(view_azimuth(s["points"][None], s["sensor_xy"][None], s["mask"][None])[0])
        assert abs(np.angle(np.exp(1j * (view - np.arctan2(-pelvis[1], -pelvis[0]))))) < np.radians(3)
    for s in three:
        at = torch.unique(s["sensor_xy"][s["mask"]], dim=0)
        assert len(at) <= 3 and (at.norm(dim=1) == 0).any()
        assert float((s["points"][..., :2] - s["sensor_xy"])[s["mask"]].norm(dim=-1).min()) > 5.0  # the views stand 5-60 m off


def test_a_moving_person_stays_in_view():
    """Regression: rays were aimed at where the window started, so a runner left them mid-window."""
    ds = PersonWindows(SampleConfig(seed=1, window=8, distance_m=(10.0, 10.0), max_views=1, max_occluders=0, sensors=("os1-128-1024",)))
    movers = [s for s in _take(ds, 12) if float((s["joints"][-1, 0, :2] - s["joints"][0, 0, :2]).norm()) > 0.9]
    assert movers
    for s in movers:
        on = (s["mask"] & (s["part"] < BACKGROUND)).sum(1)
        assert int(on.min()) >= 0.5 * int(on[0]) > 0


def test_same_seed_same_samples_and_distance_spread():
    a = _take(PersonWindows(SampleConfig(seed=3, window=2)), 12)
    b = _take(PersonWindows(SampleConfig(seed=3, window=2)), 12)
    for x, y in zip(a, b):
        assert torch.equal(x["points"], y["points"]) and torch.equal(x["part"], y["part"])
    d = np.array([float(s["distance"]) for s in a])
    assert d.min() < 20 and d.max() > 25
    near = [s for s in a if float(s["distance"]) < 20]
    assert all(int((s["mask"] & (s["part"] < BACKGROUND)).sum()) > 10 for s in near)  # a close person is seen


def test_train_and_validation_never_share_a_trial():
    clips = [c for c in library.read() if not c.mirrored]
    train = {c.trial for c in clips if split_of(c.trial) == "train"}
    val = {c.trial for c in clips if split_of(c.trial) == "val"}
    assert not train & val and 0.08 < len(val) / (len(train) + len(val)) < 0.25
    assert {t for c in clips if split_of(c.trial) == "val" for t in c.tags} >= {"walk", "run_jog"}
    ds = PersonWindows(SampleConfig(split="val"))
    assert all(split_of(c.trial) == "val" for c in ds.clips)


RIG = (("basketball-2x-os1-64", "basketball"),)


def test_rig_windows_are_seen_from_the_rigs_fixed_poses():
    """Rig views: every point was seen by one of the rig's sensors from where it stands, inside
    that sensor's fixed vertical field of view (a view pitched at the person would leave it),
    and the window's distance is to the nearest sensor."""
    from sportcap.sim.sensors import load_rig

    rig = load_rig(RIG[0][0])
    spec = rig[0].spec
    lo, hi = np.radians(spec.elevations_deg.min()) - 1e-3, np.radians(spec.elevations_deg.max()) + 1e-3
    ds = PersonWindows(SampleConfig(seed=4, window=3, sensors=("os1-64-1024",), rigs=RIG))
    seen = 0
    for s in _take(ds, 6):
        m = s["mask"]
        assert 1 <= int(s["views"]) <= len(rig)
        pelvis = s["joints"][0, 0, :2].numpy()
        assert abs(float(s["distance"]) - min(np.linalg.norm(x.position[:2] - pelvis) for x in rig)) < 0.5
        for sensor in rig:
            mine = m & (s["sensor_xy"] == torch.tensor(sensor.position[:2], dtype=torch.float32)).all(-1)
            local = (s["points"][mine].double().numpy() - sensor.position) @ sensor.rotation  # sensor frame
            el = np.arcsin(local[:, 2] / np.linalg.norm(local, axis=1))
            assert ((el >= lo) & (el <= hi)).all()
            seen += int(mine.sum())
        assert seen == 0 or int(m.sum()) <= seen  # no point from anywhere else
    assert seen > 0


def test_rig_windows_need_the_rigs_presets_and_keep_random_windows_as_they_were():
    import pytest

    with pytest.raises(ValueError, match="basketball-2x-os1-64.*os1-64-1024"):
        PersonWindows(SampleConfig(sensors=("vlp-16",), rigs=RIG))
    # regression: adding rig views left the random windows as data version 2 has them (values from
    # the code before rigs; points to 1 mm, the distance exactly as drawn)
    before = [([51, 47], (8.4106, -8.5802, 0.9916), 1, 12.5101), ([85, 80], (7.4949, 3.2341, 0.7839), 3, 8.2174),
              ([24, 25], (8.0889, 12.3998, 0.962), 1, 14.8919)]
    for s, (n, mean, views, d) in zip(_take(PersonWindows(SampleConfig(seed=6, window=2)), 3), before):
        m = s["mask"]
        assert m.sum(1).tolist() == n and int(s["views"]) == views and abs(float(s["distance"]) - d) < 1e-4
        assert np.allclose(s["points"][m].double().mean(0).numpy(), mean, atol=1e-3)


def test_near_rig_windows_stand_the_person_close_to_a_sensor_and_on_the_field():
    """rig_near_m: the person within that distance (ground plane) of one of the rig's sensors and on
    the court (the sensors stand 1.5 m off it), seen as any rig window is; a field no sensor is that
    close to is refused by name."""
    from dataclasses import replace

    import pytest

    from sportcap.sim.sensors import load_rig

    rig = load_rig(RIG[0][0])
    cfg = SampleConfig(seed=4, window=2, sensors=("os1-64-1024",), rigs=RIG, rig_near_m=4.0)
    for s in _take(PersonWindows(cfg), 5):
        start = s["joints"][0, 0, :2].numpy()  # the motion is moved so that it starts at the drawn place
        assert float(s["distance"]) <= 4.0
        assert min(np.linalg.norm(x.position[:2] - start) for x in rig) < 4.5
        assert abs(start[0]) < 14.5 and abs(start[1]) < 8.0  # the 28 x 15 m court, plus the first frame's sway
    with pytest.raises(ValueError, match="rig_near_m 1: no place on the 28 x 15 m field"):
        next(iter(PersonWindows(replace(cfg, rig_near_m=1.0))))
