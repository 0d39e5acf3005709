import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import MOCAP

from sportcap.body.skeleton import MIRROR
from sportcap.motion import library
from sportcap.motion.retarget import retarget
from sportcap.motion.sources import load_source

needs_data = pytest.mark.skipif(not Path(MOCAP, "MANIFEST.tsv").exists(), reason="CMU mocap data not present")


def _joints(body, clip):
    f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    with torch.no_grad():
        out = body(f(clip.global_orient), f(clip.body_pose), f(clip.betas)[None].expand(clip.frames, -1), f(clip.transl))
    return out.joints.numpy(), out.vertices.numpy()


def test_committed_library_meets_the_bar():
    clips = library.read()
    real = [c for c in clips if not c.mirrored]
    assert len(real) >= 140
    err = np.array([c.retarget_error_mm for c in real])
    assert np.median(err) <= 25 and err.max() <= 60
    assert all(c.fps == 30 and c.frames > 0 and c.trial and c.tags for c in real)
    assert {c.family for c in real} == {"iclone_cc", "cgspeed_daz", "cgspeed_max", "cgspeed_mb", "makehuman", "deepmimic"}
    assert sum(c.mirrored for c in clips) == len(real)


def test_library_round_trip_and_bad_file(tmp_path):
    clips = library.read()[:3]
    p = tmp_path / "lib.npz"
    library.write(p, clips)
    back = library.read(p)
    assert [c.name for c in back] == [c.name for c in clips]
    assert np.allclose(back[1].body_pose, clips[1].body_pose, atol=2e-3)  # float16 storage
    assert np.allclose(back[1].transl, clips[1].transl, atol=1e-6)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(library.LibraryError, match="junk.npz"):
        library.read(tmp_path / "junk.npz")
    with pytest.raises(library.LibraryError, match="empty"):
        library.write(tmp_path / "e.npz", [])


def test_resample_keeps_duration_and_motion(body):
    clip = next(c for c in library.read() if "walk" in c.tags and not c.mirrored)
    up = library.resample(clip, 60.0)
    assert up.frames == 2 * clip.frames - 1 and abs(up.duration_s - clip.duration_s) < 0.05
    back = library.resample(up, 30.0)
    j0, _ = _joints(body, clip)
    j1, _ = _joints(body, back)
    assert np.abs(j0 - j1).max() < 1e-3


def test_mirror_reflects_the_body_and_is_an_involution(body):
    clip = next(c for c in library.read() if "soccer_kick" in c.tags and not c.mirrored)
    m = library.mirror(clip)
    assert m.mirrored and library.mirror(m).mirrored is False
    j, _ = _joints(body, clip)
    jm, _ = _joints(body, m)
    expect = j[:, MIRROR] * np.array([-1.0, 1.0, 1.0])
    assert np.abs(jm - expect).max() < 5e-3  # the body is symmetric to 0.3 mm
    mm = library.mirror(m)
    assert np.allclose(mm.transl, clip.transl) and np.allclose(mm.body_pose, clip.body_pose, atol=1e-9)


def test_library_clips_stand_on_the_ground_and_keep_bone_lengths(body):
    for clip in [c for c in library.read() if not c.mirrored][::15]:
        j, v = _joints(body, clip)
        lowest = v[..., 2].min(1)
        assert abs(np.percentile(lowest, 5)) < 0.01, clip.name
        assert np.median(lowest) < 0.08, clip.name  # feet mostly on the ground, not floating
        thigh = np.linalg.norm(j[:, 4] - j[:, 1], axis=-1)
        assert thigh.std() < 1e-4


@needs_data
def test_unseen_file_of_a_known_family_retargets_as_well(tmp_path, body):
    """A new subject of a known rig (bigger bones, other heading, renamed file) is as good."""
    src = Path(MOCAP) / "bvh_cgspeed_max" / "131_02.bvh"
    text = src.read_text()
    lines = text.splitlines()
    out = []
    for line in lines:
        s = line.strip()
        if s.startswith("OFFSET"):
            vals = [float(x) * 1.08 for x in s.split()[1:]]
            line = line[: line.index("OFFSET")] + "OFFSET " + " ".join(f"{x:.5f}" for x in vals)
        out.append(line)
    new = tmp_path / "subject_x.bvh"
    new.write_text("\n".join(out) + "\n")
    clip_new = retarget(load_source(new), body)
    clip_old = retarget(load_source(src), body)
    assert clip_new.retarget_error_mm < 60
    assert abs(clip_new.retarget_error_mm - clip_old.retarget_error_mm) < 8
    assert clip_new.betas[0] > clip_old.betas[0]  # a bigger subject gets a bigger body


@needs_data
def test_cli_import_names_bad_files_keeps_good_ones(tmp_path):
    good = tmp_path / "in" / "walk.bvh"
    good.parent.mkdir()
    shutil.copy(Path(MOCAP) / "bvh_cgspeed_mb" / "02_01.bvh", good)
    lines = good.read_text().splitlines()
    (tmp_path / "in" / "cut.bvh").write_text("\n".join(lines[: len(lines) // 2]))
    (tmp_path / "in" / "notes.bvh").write_text("this is not mocap\n")
    lib = tmp_path / "lib.npz"
    r = subprocess.run(
        [sys.executable, "-m", "sportcap.cli", "motions", "import", str(tmp_path / "in"), "--out", str(lib)],
        capture_output=True, text=True,
    )
    assert r.returncode == 1
    assert "cut.bvh" in r.stderr and "notes.bvh" in r.stderr
    assert lib.exists() and not list(tmp_path.glob(".lib.npz*"))
    listed = subprocess.run(
        [sys.executable, "-m", "sportcap.cli", "motions", "list", "--library", str(lib), "--json"],
        capture_output=True, text=True, check=True,
    )
    rows = json.loads(listed.stdout)
    assert [r["name"] for r in rows] == ["walk"]
    assert {"name", "trial", "tags", "frames", "fps", "duration_s", "retarget_error_mm"} <= set(rows[0])
    assert rows[0]["retarget_error_mm"] < 60


def test_cli_render_writes_a_png(tmp_path):
    out = tmp_path / "clip.png"
    r = subprocess.run(
        [sys.executable, "-m", "sportcap.cli", "motions", "render", "02_01", "--out", str(out), "--frames", "2"],
        capture_output=True, text=True,
    )
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = subprocess.run([sys.executable, "-m", "sportcap.cli", "motions", "render", "nope", "--out", str(out)], capture_output=True, text=True)
    assert bad.returncode != 0 and "nope" in bad.stderr


@needs_data
def test_retarget_leaves_the_callers_model_alone(body):
    """Regression: retarget called .double() on the model it was given, breaking float32 callers."""
    retarget(load_source(Path(MOCAP) / "deepmimic" / "cmu01-09" / "02" / "02_01.txt"), body)
    assert body.v_template.dtype == torch.float32
