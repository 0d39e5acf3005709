"""A user's own official SMPL model file (.npz or the original .pkl) as a `BodyModelData`.

The SMPL licence keeps the model out of this repository; users point sportcap at their copy.
The .pkl is a Python-2 pickle holding numpy arrays, a scipy sparse J_regressor and chumpy
objects. Unpickling runs whatever the file names, so it goes through `_SMPLUnpickler`, which
resolves only a short whitelist of globals and stands in for chumpy (never imported).
"""

from __future__ import annotations

import copyreg
import os
import pickle
import zipfile
import zlib
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from sportcap.atomic import NPZ_ERRORS
from sportcap.body import asset
from sportcap.body.asset import BodyModelData, BodyModelError
from sportcap.body.skeleton import NUM_BETAS, NUM_JOINTS, PARENTS

try:  # numpy >= 2 (the name numpy 2 writes); numpy 1.x pickles say numpy.core, mapped below
    from numpy._core.multiarray import _reconstruct, scalar
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core.multiarray import _reconstruct, scalar

KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "f", "kintree_table")
NUM_POSE_FEATURES = (NUM_JOINTS - 1) * 9  # 207: (R - I) of the 23 body joints


class _ChumpyStandIn:
    """Takes the place of any chumpy class: keeps the pickled state, runs nothing."""

    def __setstate__(self, state):
        self.state = state


def _latin1_encode(text, encoding="utf-8", errors="strict"):
    # Python 3 writes bytes into protocol-2 pickles as _codecs.encode(str, "latin1").
    if encoding != "latin1":
        raise pickle.UnpicklingError(f"_codecs.encode with encoding {encoding!r}")
    return text.encode("latin1", errors)


_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy.core.multiarray", "scalar"): scalar,
    ("numpy._core.multiarray", "scalar"): scalar,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("_codecs", "encode"): _latin1_encode,
    # chumpy keeps its dirty-variable bookkeeping in a set; Python 2 spells builtins __builtin__.
    ("__builtin__", "set"): set,
    ("builtins", "set"): set,
    # Protocol 0/1 pickles rebuild plain objects through copy_reg; it only calls base.__new__
    # on classes that themselves had to pass this whitelist.
    ("copy_reg", "_reconstructor"): copyreg._reconstructor,
    ("copyreg", "_reconstructor"): copyreg._reconstructor,
    ("__builtin__", "object"): object,
    ("builtins", "object"): object,
}
for _mod in ("scipy.sparse", "scipy.sparse.csc", "scipy.sparse._csc", "scipy.sparse.csr", "scipy.sparse._csr"):
    _ALLOWED[(_mod, "csc_matrix")] = sp.csc_matrix
    _ALLOWED[(_mod, "csr_matrix")] = sp.csr_matrix


class _SMPLUnpickler(pickle.Unpickler):
    def __init__(self, file, source: Path):
        super().__init__(file, encoding="latin1")  # Python-2 str holding array bytes
        self.source = source

    def find_class(self, module, name):
        if (module, name) in _ALLOWED:
            return _ALLOWED[(module, name)]
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyStandIn
        raise BodyModelError(f"refusing to load {module}.{name} from {self.source}")


def read(path: str | os.PathLike) -> BodyModelData:
    """Read an official SMPL .npz or .pkl; every problem is a one-line BodyModelError naming the file."""
    path = Path(path)
    raw = _read_pkl(path) if path.suffix.lower() == ".pkl" else _read_npz(path)
    missing = [k for k in KEYS if k not in raw]
    if missing:
        raise BodyModelError(f"{path}: not an SMPL model file, missing {', '.join(missing)}")
    a = {k: _array(path, k, raw[k]) for k in KEYS}

    V = a["v_template"].shape[0] if a["v_template"].ndim == 2 else -1
    _need(path, a["v_template"].ndim == 2 and a["v_template"].shape[1] == 3, f"v_template must be V x 3, got {a['v_template'].shape}")
    _need(path, a["shapedirs"].ndim == 3 and a["shapedirs"].shape[:2] == (V, 3), f"shapedirs must be {V} x 3 x S, got {a['shapedirs'].shape}")
    _need(path, a["posedirs"].shape == (V, 3, NUM_POSE_FEATURES), f"posedirs must be {V} x 3 x {NUM_POSE_FEATURES}, got {a['posedirs'].shape}")
    _need(path, a["kintree_table"].shape == (2, NUM_JOINTS), f"kintree_table must be 2 x {NUM_JOINTS}, got {a['kintree_table'].shape}")
    _need(path, a["f"].ndim == 2 and a["f"].shape[1] == 3, f"f must be F x 3, got {a['f'].shape}")

    # Row 0 holds parents, row 1 joint ids; the root's "parent" is uint32(-1) = 4294967295.
    kt = a["kintree_table"].astype(np.int64)
    parents = kt[0].copy()
    if not 0 <= parents[0] < NUM_JOINTS:
        parents[0] = -1
    _need(path, np.array_equal(kt[1], np.arange(NUM_JOINTS)) and np.array_equal(parents, PARENTS),
          "kintree_table is not SMPL's 24-joint tree")

    S = a["shapedirs"].shape[2]
    data = BodyModelData(
        v_template=a["v_template"].astype(np.float64),
        shapedirs=a["shapedirs"][:, :, :NUM_BETAS].astype(np.float64),  # SMPL 1.1 files have 300
        j_regressor=a["J_regressor"].astype(np.float64),
        weights=a["weights"].astype(np.float64),
        faces=a["f"].astype(np.int64),
        parents=parents,
        # smplx's layout: pose_feature (B x 207) @ posedirs (207 x V*3), vertex-major columns.
        posedirs=a["posedirs"].reshape(-1, NUM_POSE_FEATURES).T.astype(np.float64),
        sparkle=None,  # built elsewhere, from this mesh
        meta={"source": f"official SMPL file {path.name}", "file_format": path.suffix.lower().lstrip("."),
              "betas_in_file": int(S)},
    )
    return asset.validate(data, str(path))


def _need(path: Path, ok: bool, what: str) -> None:
    if not ok:
        raise BodyModelError(f"{path}: {what}")


def _read_npz(path: Path) -> dict:
    try:
        z = np.load(path, allow_pickle=False)  # a sportcap loader never unpickles an .npz
    except NPZ_ERRORS as e:
        raise BodyModelError(f"{path}: not a readable SMPL .npz ({e})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise BodyModelError(f"{path}: a single .npy array, not an SMPL .npz archive")
    out = {}
    with z:
        for k in z.files:
            try:
                out[k] = z[k]
            except ValueError as e:
                if "allow_pickle" not in str(e):
                    raise BodyModelError(f"{path}: cannot read {k} ({e})") from None
                raise BodyModelError(
                    f"{path}: {k} is a pickled object (e.g. a scipy sparse matrix); re-save it dense, "
                    f"e.g. np.savez(..., {k}=m.toarray()), since sportcap does not unpickle .npz files"
                ) from None
            except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as e:
                raise BodyModelError(f"{path}: {k} is damaged or truncated ({e})") from None
    return out


def _read_pkl(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            obj = _SMPLUnpickler(f, path).load()
    except BodyModelError:
        raise
    except OSError as e:
        raise BodyModelError(f"{path}: cannot read ({e})") from None
    except Exception as e:  # truncated or not a pickle: EOFError, UnpicklingError, ValueError, ...
        raise BodyModelError(f"{path}: not a readable SMPL .pkl ({type(e).__name__}: {e})") from None
    if not isinstance(obj, dict):
        raise BodyModelError(f"{path}: pickle holds a {type(obj).__name__}, not an SMPL model dict")
    return obj


def _array(path: Path, key: str, value) -> np.ndarray:
    """A pickled value as a dense numpy array (sparse -> dense, chumpy Ch -> its 'x')."""
    if isinstance(value, _ChumpyStandIn):
        state = value.state if isinstance(getattr(value, "state", None), dict) else {}
        if "x" not in state:
            raise BodyModelError(f"{path}: {key} is a chumpy expression without a stored array")
        return _array(path, key, state["x"])
    if sp.issparse(value):
        try:
            return np.asarray(value.toarray())
        except Exception as e:  # a sparse matrix pickled by a very different scipy
            raise BodyModelError(f"{path}: {key} is an unreadable sparse matrix ({e})") from None
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise BodyModelError(f"{path}: {key} is not a numeric array (dtype {arr.dtype})")
    return arr
