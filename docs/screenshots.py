"""Screenshots for the docs: report.html in headless Chromium, one frame of an animation.

    python docs/screenshots.py out/reproduce/report.html out/simulate/animation.gif [docs/img]

Needs Chromium (`apt-get install chromium`); the flags are those that work on the project's
closed-network machines. Writes report.png (the first screen) and
animation_frame.png (the middle frame of the GIF).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]


def chromium_screenshot(page: Path, out: Path, width: int, height: int) -> Path:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise SystemExit("needs Chromium: apt-get install chromium")
    with tempfile.TemporaryDirectory() as profile:
        cmd = [exe, *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}"]
        cmd += [f"--screenshot={out}", page.resolve().as_uri()]
        subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return out


def main() -> None:
    report, animation = Path(sys.argv[1]), Path(sys.argv[2])
    dest = Path(sys.argv[3]) if len(sys.argv) > 3 else Path("docs/img")
    dest.mkdir(parents=True, exist_ok=True)
    print(chromium_screenshot(report, dest / "report.png", 1280, 900))
    from PIL import Image

    with Image.open(animation) as im:
        im.seek(im.n_frames // 2)
        im.convert("RGB").save(dest / "animation_frame.png")
    print(dest / "animation_frame.png")


if __name__ == "__main__":
    main()
