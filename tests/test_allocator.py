"""sportcap.allocator: freed memory kept for reuse (glibc), and the switch that leaves it alone."""

import os
import platform
import subprocess
import sys

import pytest

from sportcap.allocator import ENV, in_use_bytes, keep_freed_memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"

# Runs a layer-sized workload (36 MB activations, above glibc's largest mmap threshold) eight
# times in a fresh process; prints whether the setting was applied and each run's page faults.
FAULTS = """
import resource, torch
from sportcap.allocator import keep_freed_memory
print(keep_freed_memory())
faults = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_minflt
lin, x = torch.nn.Linear(64, 128), torch.randn(70_000, 64)
with torch.no_grad():
    for _ in range(8):
        before = faults()
        y = torch.relu(lin(x))
        z = torch.relu(y * 2 + 1)
        del y, z
        print(faults() - before)
"""


def _faults(choice: str) -> tuple[str, list[int]]:
    r = subprocess.run([sys.executable, "-c", FAULTS], env=os.environ | {ENV: choice, "OMP_NUM_THREADS": "1"},
                       capture_output=True, text=True, check=True)
    applied, *faults = r.stdout.split()
    return applied, [int(f) for f in faults]


@pytest.mark.skipif(not GLIBC, reason="mallopt is glibc's")
def test_kept_memory_is_reused_instead_of_faulted_in_again():
    (kept_on, kept), (system_on, system) = _faults("keep"), _faults("system")
    assert kept_on == "True" and system_on == "False"
    steady_kept, steady_system = sum(kept[4:]), sum(system[4:])  # after the heap has grown to the workload
    if steady_system < 50_000:
        pytest.skip(f"this C library already reuses the memory ({steady_system} page faults in 4 runs)")
    assert steady_kept < steady_system / 4, (kept, system)


@pytest.mark.skipif(not GLIBC, reason="mallinfo2 is glibc's")
def test_in_use_counts_what_is_allocated_until_it_is_freed():
    import numpy as np

    before = in_use_bytes()
    if before is None:
        pytest.skip("glibc before 2.33 has no mallinfo2")
    a = np.ones(8 << 20)  # 64 MiB, mmapped or from the heap, whichever the thresholds say
    held = in_use_bytes()
    del a
    assert held - before >= 64 << 20 and in_use_bytes() < held - (60 << 20)


def test_system_leaves_the_allocator_alone(monkeypatch):
    monkeypatch.setenv(ENV, "system")
    assert keep_freed_memory() is False


def test_a_bad_setting_is_an_error_naming_the_variable(monkeypatch, capsys):
    from sportcap.cli import main

    monkeypatch.setenv(ENV, "jemalloc")
    with pytest.raises(ValueError, match=ENV):
        keep_freed_memory()
    assert main(["process", "missing.mcap", "--out", "x"]) == 1
    assert ENV in capsys.readouterr().err


def test_bench_pipeline_compares_the_allocators_in_child_processes(tmp_path, capsys):
    from sportcap.bench import bench_pipeline

    rows = bench_pipeline(tmp_path, players=3, duration_s=1.0, seed=5, repeats=1, threads=1, baseline="system-allocator")
    assert [r["variant"] for r in rows] == ["kept memory", "system"]
    assert all(r["frames_per_s"] > 0 and "pose" in r["per_stage_ms"] for r in rows)
    assert "outputs byte-identical" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown baseline 'jemalloc'"):
        bench_pipeline(tmp_path, players=3, duration_s=1.0, seed=5, repeats=1, baseline="jemalloc")
