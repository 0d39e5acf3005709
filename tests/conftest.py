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
