"""`--device`: the CPU unless asked; a device this machine lacks is a one-line error before any work;
on a machine with a GPU, `process --device cuda` gives the CPU's tracks and nearly its bodies."""

import json

import numpy as np
import pytest
import torch

from sportcap.cli import main
from sportcap.device import describe, resolve_device
from sportcap.errors import ConfigError

NO_CUDA = not torch.cuda.is_available()


def test_cpu_is_always_there_and_a_missing_device_is_named():
    assert resolve_device("cpu") == "cpu" and describe("cpu") == "cpu"
    with pytest.raises(ConfigError, match="--device tpu: not a torch device"):
        resolve_device("tpu")
    if NO_CUDA:
        with pytest.raises(ConfigError, match="--device cuda: .*leave --device out to run on the CPU"):
            resolve_device("cuda")
    else:
        with pytest.raises(ConfigError, match=r"--device cuda:99: this machine has \d+ CUDA GPU"):
            resolve_device("cuda:99")


@pytest.mark.skipif(not NO_CUDA, reason="this machine has a CUDA GPU")
def test_process_and_train_asked_for_cuda_without_one_say_so_in_one_line(tmp_path, capsys):
    log = tmp_path / "any.mcap"
    log.write_bytes(b"x")
    assert main(["process", str(log), "--out", str(tmp_path / "out"), "--device", "cuda"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--device cuda" in err and not (tmp_path / "out").exists()
    assert main(["train", "--out", str(tmp_path / "run"), "--device", "cuda", "--steps", "1"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--device cuda" in err and not (tmp_path / "run").exists()


@pytest.mark.skipif(NO_CUDA, reason="needs a CUDA GPU")
def test_process_on_cuda_gives_the_cpus_results(body, tmp_path, capsys):
    from sportcap.commands.run import default_rig
    from sportcap.export.bodies import read_bodies
    from sportcap.sim.session import SimConfig, simulate
    from sportcap.sparkle import checkpoint
    from sportcap.sparkle.model import ModelConfig, Sparkle

    simulate(SimConfig(venue="basketball", sensors=default_rig("basketball"), scenario="basketball", players=3,
                       duration_s=2.0, seed=3, sim_rate_hz=10.0), tmp_path / "s", progress=False)
    torch.manual_seed(0)
    cfg = ModelConfig(point_width=32, gru_width=32, local_width=16, anchor_width=32, heads=2, solver_width=32)
    ckpt = checkpoint.write(tmp_path / "tiny.pt", Sparkle(cfg, body.data), meta={"window": 8})
    runs = {}
    for device in ("cpu", "cuda"):
        out = tmp_path / device
        argv = ["process", str(tmp_path / "s" / "session.mcap"), "--out", str(out), "--venue", "basketball",
                "--checkpoint", str(ckpt), "--quiet", "--device", device]
        assert main(argv) == 0, capsys.readouterr().err
        runs[device] = out
    assert "pose network on cuda:0 (" in capsys.readouterr().err
    assert json.loads((runs["cuda"] / "summary.json").read_text())["pose"]["device"] == "cuda"
    assert (runs["cuda"] / "tracks.csv").read_bytes() == (runs["cpu"] / "tracks.csv").read_bytes()
    a, b = read_bodies(runs["cpu"] / "bodies.npz"), read_bodies(runs["cuda"] / "bodies.npz")
    assert np.array_equal(np.isnan(a["joints"]), np.isnan(b["joints"]))
    np.testing.assert_allclose(a["joints"], b["joints"], atol=2e-3)  # float32 kernels differ; millimetres
