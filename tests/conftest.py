import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

# The CMU mocap lives in shared/ beside the repository (as CI lays it out); SPORTCAP_MOCAP overrides.
MOCAP = os.environ.get(
    "SPORTCAP_MOCAP", os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "mocap", "cmu"))
)


@pytest.fixture(scope="session")
def body():
    from sportcap.body.model import load_body_model

    return load_body_model()


@pytest.fixture(scope="session")
def body64(body):
    from sportcap.body.model import BodyModel

    return BodyModel(body.data).double()


def load_tool(name: str):
    """A script of tools/ as a module (tools/ is not a package)."""
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "tools", f"{name}.py")
    spec = importlib.util.spec_from_file_location(f"tools_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def tiny_checkpoint(body, tmp_path_factory):
    """A random-weight Sparkle with an 8-frame window: the pipeline's plumbing, not the bodies."""
    import torch

    from sportcap.sparkle import checkpoint
    from sportcap.sparkle.model import ModelConfig, Sparkle

    torch.manual_seed(0)
    cfg = ModelConfig(point_width=32, gru_width=32, local_width=16, anchor_width=32, heads=2, solver_width=32)
    return checkpoint.write(tmp_path_factory.mktemp("ckpt") / "tiny.pt", Sparkle(cfg, body.data), meta={"window": 8})


@pytest.fixture(scope="session")
def tiny_session(tmp_path_factory):
    """tools/fuzz_logs.py's session, simulated once: 2 s of basketball, 4 players, two VLP-16
    (20 frames of about 50k points; session.mcap and gt.npz)."""
    return load_tool("fuzz_logs").simulate_session(tmp_path_factory.mktemp("tiny_session")).parent
