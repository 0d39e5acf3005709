"""Sparkle's network: shapes, gradients, losses, and that it can fit a batch."""

import torch

from sportcap.body.lbs import matrix_to_axis_angle, posed_joints
from sportcap.body.model import load_body_model
from sportcap.sim.samples import PersonWindows, SampleConfig
from sportcap.sparkle.model import (
    ModelConfig,
    Sparkle,
    centre_frames,
    losses,
    parameter_count,
    rotation_targets,
    total_loss,
)


def _batch(n=2, window=3):
    it = iter(PersonWindows(SampleConfig(seed=5, window=window, max_points=64)))
    items = [next(it) for _ in range(n)]
    batch = {k: torch.stack([b[k] for b in items]) for k in items[0]}
    centre = batch["joints"][:, :1, :1].clone()  # normalise each window about its first pelvis
    for k in ("points", "joints", "anchors", "transl"):
        batch[k] = batch[k] - (centre if batch[k].dim() == 4 else centre[:, :, 0])
    batch["points"] = batch["points"] * batch["mask"][..., None]
    return batch


def test_forward_shapes_and_gradients():
    torch.manual_seed(0)
    model = Sparkle(ModelConfig(point_width=32, gru_width=32, local_width=16, anchor_width=32, heads=2, solver_width=32), load_body_model().data)
    b = _batch()
    out = model(b["points"], b["mask"])
    B, T = b["mask"].shape[:2]
    assert out["joints"].shape == (B, T, 24, 3) and out["anchors"].shape == (B, T, 32, 3)
    assert out["part_logits"].shape == (B, T, 64, 25) and out["anchor_logits"].shape == (B, T, 64, 33)
    assert out["rotations"].shape == (B, T, 24, 3, 3) and out["betas"].shape == (B, 10)
    R = out["rotations"]
    assert torch.allclose(R.transpose(-1, -2) @ R, torch.eye(3).expand_as(R), atol=1e-4)
    loss = total_loss(losses(out, b))
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert parameter_count(model) > 10_000


def test_the_solver_bodys_joints_are_the_body_models_about_the_pelvis():
    """smpl_joints (the optional joint loss's input) is the body model posed with the solver's
    rotations and shape, pelvis at the origin; its loss is zero on the ground truth's own body."""
    torch.manual_seed(0)
    body = load_body_model()
    model = Sparkle(ModelConfig(point_width=32, gru_width=32, local_width=16, anchor_width=32, heads=2, solver_width=32), body.data)
    b = _batch()
    out = model(b["points"], b["mask"])
    B, T = out["rotations"].shape[:2]
    aa = matrix_to_axis_angle(out["rotations"].reshape(-1, 3, 3)).reshape(B * T, 72)
    posed = body(aa[:, :3], aa[:, 3:], out["betas"].repeat_interleave(T, 0)).joints.reshape(B, T, 24, 3)
    assert torch.allclose(out["smpl_joints"], posed - posed[:, :, :1], atol=1e-4)
    assert float(losses(out, b)["smpl_joints"].detach()) > 0.1
    # on the ground truth's own rotations and shape the term is zero: FK and the target agree
    rest = model.j_template + torch.einsum("bs,jks->bjk", b["betas"][:, :10], model.j_shapedirs)
    own = out | {"smpl_joints": posed_joints(rotation_targets(b), rest, model.parents)}
    assert float(losses(own, b)["smpl_joints"].detach()) < 1e-3
    with torch.no_grad():  # inference skips it (the pipeline poses the whole body itself)
        assert "smpl_joints" not in losses(model.eval()(b["points"], b["mask"]), b)


def test_it_fits_one_batch():
    torch.manual_seed(0)
    model = Sparkle(ModelConfig(point_width=32, gru_width=32, local_width=16, anchor_width=32, heads=2, solver_width=32), load_body_model().data)
    b = _batch()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        parts = losses(model(b["points"], b["mask"]), b)
        loss = total_loss(parts)
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.3 * first


def test_centre_frames_removes_each_frames_ground_position():
    # A runner's points move metres within a window; the PointNet must see them about their frame.
    pts = torch.randn(2, 3, 5, 3) + torch.tensor([4.0, -2.0, 1.0])
    pts[:, 1] += torch.tensor([2.5, 1.0, 0.0])  # frame 1 is 2.7 m further on
    mask = torch.ones(2, 3, 5, dtype=torch.bool)
    mask[0, 2, 3:] = False
    local, centroid = centre_frames(pts, mask)
    m = mask[..., None].float()
    mean = (local * m).sum(2) / m.sum(2)
    assert torch.allclose(mean[..., :2], torch.zeros(2, 3, 2), atol=1e-5)  # ground position gone
    assert torch.allclose(local[..., 2][mask], pts[..., 2][mask])  # heights kept
    assert (local[0, 2, 3:] == 0).all()  # padding zeroed
    assert torch.allclose(centroid[0, 2], pts[0, 2, :3].mean(0))


def test_heading_error_is_the_ground_plane_angle_between_facings():
    from scipy.spatial.transform import Rotation

    from sportcap.body.lbs import heading_error_deg

    stand = Rotation.from_euler("x", 90, degrees=True)  # SMPL's y up -> the scene's z up, facing -y
    R = lambda yaw, tilt=0.0: torch.as_tensor(  # noqa: E731
        (Rotation.from_euler("z", yaw, degrees=True) * stand * Rotation.from_euler("x", tilt, degrees=True)).as_matrix(),
        dtype=torch.float32)
    got = heading_error_deg(torch.stack([R(30), R(-170), R(0, tilt=40)]), torch.stack([R(0), R(170), R(0)]))
    assert torch.allclose(got, torch.tensor([30.0, 20.0, 0.0]), atol=1e-3)  # leaning forward keeps the heading
