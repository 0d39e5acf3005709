"""The wheel holds what an installed sportcap runs with outside the checkout: every module, every
named config (sportcap/configs/<kind>/*.yaml) and every shipped asset (sportcap/*/assets)."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_holds_every_module_config_and_asset(tmp_path):
    # built from a copy, so that the build's own folders (build/, *.egg-info) stay out of the checkout
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "sportcap", src / "sportcap", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                        "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (wheel,) = (tmp_path / "dist").glob("sportcap-*.whl")
    inside = set(zipfile.ZipFile(wheel).namelist())
    package = src / "sportcap"
    need = {p for p in package.rglob("*") if p.is_file() and "__pycache__" not in p.parts and
            (p.suffix == ".py" or "configs" in p.relative_to(package).parts[:1] or p.parent.name == "assets")}
    assert {p for p in need if "configs" in p.parts} and {p for p in need if p.parent.name == "assets"}
    missing = sorted(str(p.relative_to(src)) for p in need if str(p.relative_to(src)) not in inside)
    assert not missing, f"not in {wheel.name}: {missing}"
    entry = next(n for n in inside if n.endswith(".dist-info/entry_points.txt"))
    assert "sportcap = sportcap.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()
