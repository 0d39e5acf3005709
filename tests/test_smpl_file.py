"""Loading official SMPL files (.npz / .pkl) without chumpy and without unsafe unpickling.

No official SMPL file can ship with the repository, so the tests write the default asset in
the official key layout (and, for the .pkl, with chumpy-looking objects and a sparse regressor).
"""

import os
import pickle
import subprocess
import sys
import types

import numpy as np
import pytest
import scipy.sparse as sp
import torch
from scipy.spatial.transform import Rotation

from sportcap.body import asset, smpl_file
from sportcap.body.asset import BodyModelError
from sportcap.body.model import load_body_model
from sportcap.body.skeleton import NUM_JOINTS, PARENTS

torch.set_num_threads(1)

ROOT_PARENT = 4294967295  # uint32(-1), as in the official kintree_table


class Ch:
    """Pickles like chumpy.ch.Ch does in the official .pkl: the array in state['x']."""

    def __init__(self, x):
        self.x = x
        self._dirty_vars = {"x"}  # a set, like chumpy's: pickled via __builtin__.set
        self._itr = None


Ch.__module__ = "chumpy.ch"


def write_official(path, d, protocol=2):
    """Write an official-layout dict: .npz as plain arrays, .pkl the way the SMPL release does."""
    if str(path).endswith(".npz"):
        np.savez(path, **d)
        return
    d = dict(d, bs_style="lbs", J=d["J_regressor"] @ d["v_template"])  # extra keys, ignored
    d["J_regressor"] = sp.csc_matrix(d["J_regressor"])
    d["shapedirs"], d["posedirs"] = Ch(d["shapedirs"]), Ch(d["posedirs"])
    # Register a fake chumpy only while dumping, so that the pickle names chumpy.ch.Ch.
    pkg, mod = types.ModuleType("chumpy"), types.ModuleType("chumpy.ch")
    mod.Ch, pkg.ch = Ch, mod
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(sys.modules, "chumpy", pkg)
        mp.setitem(sys.modules, "chumpy.ch", mod)
        with open(path, "wb") as f:
            pickle.dump(d, f, protocol=protocol)  # 2: the Python-2 era protocol
    assert b"chumpy.ch" in open(path, "rb").read(4096 * 1024)


def kintree():
    return np.stack([np.where(PARENTS < 0, ROOT_PARENT, PARENTS), np.arange(NUM_JOINTS)]).astype(np.int64)


def official_from_default(posedirs, betas=300):
    """The default model in the official layout; float32 is lossless (the asset stores float32)."""
    d = asset.read()
    V = d.v_template.shape[0]
    extra = 0.01 * np.random.default_rng(1).standard_normal((V, 3, betas - 10), np.float32)  # SMPL 1.1: 300
    f32 = lambda a: a.astype(np.float32)  # noqa: E731
    return dict(
        v_template=f32(d.v_template), shapedirs=f32(np.concatenate([d.shapedirs, extra], axis=2)),
        posedirs=f32(posedirs), J_regressor=f32(d.j_regressor), weights=f32(d.weights),
        f=d.faces.astype(np.uint32), kintree_table=kintree(),
    )


def tiny_official():
    """A 4-vertex model in the official layout, for the error cases (fast to write)."""
    rng = np.random.default_rng(2)
    weights = np.zeros((4, NUM_JOINTS))
    weights[:, 0] = 1.0
    return dict(
        v_template=rng.normal(size=(4, 3)), shapedirs=rng.normal(size=(4, 3, 10)), posedirs=np.zeros((4, 3, 207)),
        J_regressor=np.full((NUM_JOINTS, 4), 0.25), weights=weights, f=np.array([[0, 1, 2], [1, 2, 3]], np.uint32),
        kintree_table=kintree(),
    )


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Official-layout copies of the default model, zero and random pose correctives, both formats."""
    tmp = tmp_path_factory.mktemp("smpl")
    V = asset.read().v_template.shape[0]
    rand = np.random.default_rng(0).normal(0, 0.01, (V, 3, 207)).astype(np.float32)
    out = {"posedirs": rand.astype(np.float64)}
    for ext in ("npz", "pkl"):
        out[ext, "zero"] = tmp / f"SMPL_NEUTRAL_zero.{ext}"  # 300 betas like SMPL 1.1's .npz; 1.0's .pkl has 10
        write_official(out[ext, "zero"], official_from_default(np.zeros_like(rand), betas=300 if ext == "npz" else 10))
        out[ext, "rand"] = tmp / f"SMPL_NEUTRAL_rand.{ext}"  # 10 betas keep the files small
        write_official(out[ext, "rand"], official_from_default(rand, betas=10))
    return out


def random_inputs(B=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return dict(
        global_orient=torch.randn(B, 3, generator=g) * 0.5, body_pose=torch.randn(B, 69, generator=g) * 0.4,
        betas=torch.randn(B, 10, generator=g), transl=torch.randn(B, 3, generator=g),
    )


@pytest.mark.parametrize("ext", ["npz", "pkl"])
def test_zero_posedirs_match_default_model(files, ext):
    ref, got = load_body_model(), load_body_model(files[ext, "zero"])
    data, default = got.data, ref.data
    assert data.meta["betas_in_file"] == (300 if ext == "npz" else 10)
    assert data.shapedirs.shape == default.shapedirs.shape  # the first 10 kept
    np.testing.assert_allclose(data.shapedirs, default.shapedirs)
    np.testing.assert_allclose(data.j_regressor, default.j_regressor)  # sparse -> dense for the .pkl
    assert data.posedirs.shape == (207, default.v_template.shape[0] * 3)
    assert data.sparkle is None and data.meta["source"] == f"official SMPL file {files[ext, 'zero'].name}"
    np.testing.assert_array_equal(data.parents, PARENTS)
    assert got.num_betas == 10
    inputs = random_inputs()
    with torch.no_grad():
        a, b = ref(**inputs), got(**inputs)
    for name in ("vertices", "joints", "transforms"):
        torch.testing.assert_close(getattr(b, name), getattr(a, name), atol=1e-5, rtol=0)
    assert "chumpy" not in sys.modules  # the stand-in was used, chumpy never imported


@pytest.mark.parametrize("ext", ["npz", "pkl"])
def test_posedirs_follow_smplx_layout(files, ext):
    """Nonzero correctives move each rest vertex by pose_feature @ posedirs, then get skinned."""
    zero = load_body_model(files[ext, "zero"]).double()
    rand = load_body_model(files[ext, "rand"]).double()
    inputs = {k: v.double() for k, v in random_inputs(B=2, seed=1).items()}
    with torch.no_grad():
        a, b = zero(**inputs), rand(**inputs)
    torch.testing.assert_close(b.joints, a.joints)  # correctives never move the joints

    # By hand, from the official (V, 3, 207) array: feature = (R_j - I) of joints 1..23, row-major.
    R = Rotation.from_rotvec(inputs["body_pose"].numpy().reshape(-1, 3)).as_matrix().reshape(2, 23, 3, 3)
    feature = (R - np.eye(3)).reshape(2, 207)
    offset = np.einsum("bp,vkp->bvk", feature, files["posedirs"])
    # Skinning is linear in the rest vertex: the offset is turned by the blended joint rotation.
    rot = a.transforms[:, :, :3, :3].numpy()
    expected = np.einsum("vj,bjkl,bvl->bvk", asset.read().weights, rot, offset)
    assert np.abs(expected).max() > 1e-3  # the test sees the correctives
    np.testing.assert_allclose((b.vertices - a.vertices).numpy(), expected, atol=1e-8)


def evil_payloads(marker):
    cmd = f"echo pwned > {marker}"
    return [
        (os.system, (cmd,)),
        (eval, (f"__import__('os').system({cmd!r})",)),
        (subprocess.call, (["sh", "-c", cmd],)),
    ]


@pytest.mark.parametrize("which", [0, 1, 2])
def test_malicious_pickle_is_refused(tmp_path, which):
    marker = tmp_path / "pwned.txt"
    func, args = evil_payloads(marker)[which]

    class Evil:
        def __reduce__(self):
            return func, args

    payload = pickle.dumps({"v_template": Evil()}, protocol=2)
    path = tmp_path / "evil.pkl"
    path.write_bytes(payload)
    with pytest.raises(BodyModelError, match="refusing to load .* from .*evil.pkl"):
        smpl_file.read(path)
    assert not marker.exists()
    if which == 0:  # the payload is live: a plain unpickler does run it
        pickle.loads(payload)
        assert marker.exists()


@pytest.mark.parametrize("ext,protocol", [("npz", None), ("pkl", 0), ("pkl", 2), ("pkl", 4)])
def test_tiny_official_files_load(tmp_path, ext, protocol):
    """Older pickles (protocol 0 goes through copy_reg) and re-saved ones (4) load too."""
    write_official(tmp_path / f"m.{ext}", tiny_official(), protocol)
    data = smpl_file.read(tmp_path / f"m.{ext}")
    assert data.v_template.shape == (4, 3) and data.posedirs.shape == (207, 12)
    np.testing.assert_allclose(data.j_regressor, 0.25)


@pytest.mark.parametrize("ext", ["npz", "pkl"])
def test_truncated_and_garbage_files(tmp_path, ext):
    good = tmp_path / f"good.{ext}"
    write_official(good, tiny_official())
    blob = good.read_bytes()
    for name, content in (("truncated", blob[: len(blob) // 2]), ("empty", b""), ("garbage", b"not a model\n" * 10)):
        path = tmp_path / f"{name}.{ext}"
        path.write_bytes(content)
        with pytest.raises(BodyModelError, match=f"{name}.{ext}"):
            smpl_file.read(path)


@pytest.mark.parametrize("ext", ["npz", "pkl"])
def test_wrong_kintree(tmp_path, ext):
    d = tiny_official()
    d["kintree_table"][0, 5] = 1  # right_knee under the left hip
    write_official(tmp_path / f"m.{ext}", d)
    with pytest.raises(BodyModelError, match=f"m.{ext}: kintree_table"):
        smpl_file.read(tmp_path / f"m.{ext}")


@pytest.mark.parametrize("ext", ["npz", "pkl"])
def test_missing_key(tmp_path, ext):
    d = tiny_official()
    del d["weights"]
    write_official(tmp_path / f"m.{ext}", d)
    with pytest.raises(BodyModelError, match=f"m.{ext}: .*missing weights"):
        smpl_file.read(tmp_path / f"m.{ext}")


def test_wrong_shape(tmp_path):
    d = tiny_official()
    d["posedirs"] = np.zeros((4, 3, 200))
    write_official(tmp_path / "m.npz", d)
    with pytest.raises(BodyModelError, match="m.npz: posedirs must be 4 x 3 x 207"):
        smpl_file.read(tmp_path / "m.npz")


def test_npz_with_sparse_regressor_asks_for_dense(tmp_path):
    d = tiny_official()
    d["J_regressor"] = np.array(sp.csc_matrix(d["J_regressor"]), dtype=object)  # how np.savez stores it
    write_official(tmp_path / "m.npz", d)
    with pytest.raises(BodyModelError, match="m.npz: J_regressor is a pickled object.*toarray"):
        smpl_file.read(tmp_path / "m.npz")
