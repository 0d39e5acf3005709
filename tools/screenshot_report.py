"""A screenshot of report.html as headless Chromium draws it from disk (no server, no network).

    python tools/screenshot_report.py out/session/report.html --out docs/analytics_report.png

Runs Debian's Chromium (`apt-get install -y chromium`) headless with a fresh profile, no GPU and
no background networking on the file:// URL, and writes the page's top `--width` x `--height`
pixels as a PNG reduced to a 256-colour palette (a few hundred kB), under a temporary name and
renamed.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.atomic import atomic_path

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
]


def chromium() -> str:
    path = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
    if path is None:
        raise SystemExit("screenshot_report: no chromium (apt-get install -y chromium)")
    return path


def screenshot(page: Path, out: Path, width: int, height: int, timeout_s: float = 90.0) -> Path:
    with tempfile.TemporaryDirectory() as profile, atomic_path(out) as tmp:
        raw = Path(profile) / "shot.png"
        cmd = [
            chromium(),
            *FLAGS,
            f"--user-data-dir={profile}",
            f"--screenshot={raw}",
            f"--window-size={width},{height}",
            page.resolve().as_uri(),
        ]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
        if r.returncode != 0 or not raw.is_file():
            raise SystemExit(f"screenshot_report: chromium failed ({r.returncode}): {r.stderr.strip()[-500:]}")
        Image.open(raw).convert("RGB").quantize(256).save(tmp, optimize=True)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("report", type=Path, help="report.html of `sportcap analytics`")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--width", type=int, default=1280, help="window width, px (default 1280)")
    p.add_argument(
        "--height", type=int, default=2400, help="window height, px: the part of the page drawn (default 2400)"
    )
    args = p.parse_args(argv)
    if not args.report.is_file():
        raise SystemExit(f"screenshot_report: {args.report}: no such file")
    out = screenshot(args.report, args.out, args.width, args.height)
    print(f"wrote {out} ({out.stat().st_size // 1024} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
