"""A PNG of a saved rerun recording, made headless: ``python scripts/rrd_screenshot.py IN.rrd OUT.png``.

Needs the ``viewer`` extra and a Vulkan software renderer (Debian: ``apt-get install mesa-vulkan-drivers``).
The viewer is bound to loopback and closed afterwards; ``--step K`` puts the time cursor on step K.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path


def main() -> int:
    import rerun as rr

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("rrd")
    p.add_argument("png")
    p.add_argument("--step", type=int, default=None, help="planning step to show (default: the last)")
    p.add_argument("--port", type=int, default=9877)
    args = p.parse_args()
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent))
    viewer = rr.Viewer.spawn(
        headless=True,
        port=args.port,
        executable_path=exe,
        extra_args=["--bind", "127.0.0.1"],
        hide_welcome_screen=True,
    )
    try:
        viewer.open(str(Path(args.rrd).resolve()))
        time.sleep(3.0)  # let the recording load and the views lay themselves out
        if args.step is not None:
            viewer.set_time(timeline="step", sequence=args.step, play_state="paused")
        time.sleep(2.0)
        png = viewer.take_screenshot(max_size=1400)
        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        Path(args.png).write_bytes(png)
    finally:
        viewer.quit() if hasattr(viewer, "quit") else viewer.close()
    print(f"wrote {args.png} ({len(png)} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
