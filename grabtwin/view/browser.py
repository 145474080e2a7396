"""The browser the view's tests and benchmark drive: Debian's chromium,
headless, through playwright (a browser that downloads itself cannot be
fetched on the project's machines).

    python -m grabtwin.view.browser --install   # apt-get install chromium, only when it is not on PATH

WebGL in headless chromium runs on SwiftShader (software): LAUNCH_ARGS.
The page itself is composited in software (--disable-gpu-compositing), as
chromium does on a machine without a usable GPU: composited through
SwiftShader instead, each frame of the page cost the GPU process about four
times as much (BENCHMARKS.md, the view), and SwiftShader is left to what
only it can do, the 3D canvas's WebGL.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys

INSTALL_HINT = ("install Debian's chromium: `apt-get update && apt-get install -y chromium` "
                "(or `.venv/bin/python -m grabtwin.view.browser --install`)")
LAUNCH_ARGS = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
               "--disable-gpu-compositing", "--webgl-antialiasing-mode=none", "--no-sandbox", "--disable-dev-shm-usage")
NAMES = ("chromium", "chromium-browser")


class BrowserMissing(RuntimeError):
    """No chromium on PATH; the message says how to install it."""


def chromium_path() -> str:
    """The chromium executable on PATH, or BrowserMissing saying how to install it."""
    for name in NAMES:
        path = shutil.which(name)
        if path:
            return path
    raise BrowserMissing(f"no chromium on PATH: {INSTALL_HINT}")


def launch(playwright, **kwargs):
    """A headless chromium with WebGL (SwiftShader), from a playwright instance."""
    return playwright.chromium.launch(executable_path=chromium_path(), headless=True, args=list(LAUNCH_ARGS),
                                      **kwargs)


def install() -> int:
    """apt-get install chromium when it is not on PATH; 0 when it is there after."""
    try:
        print(f"chromium: {chromium_path()}")
        return 0
    except BrowserMissing:
        pass
    sudo = [] if os.geteuid() == 0 else (["sudo"] if shutil.which("sudo") else None)
    if sudo is None or shutil.which("apt-get") is None:
        print(f"grabtwin.view.browser: cannot install chromium here: {INSTALL_HINT}", file=sys.stderr)
        return 1
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for command in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "chromium"]):
        done = subprocess.run(sudo + command, env=env, stdout=subprocess.DEVNULL)
        if done.returncode != 0:
            print(f"grabtwin.view.browser: {' '.join(command)} failed ({done.returncode}): {INSTALL_HINT}",
                  file=sys.stderr)
            return 1
    try:
        print(f"chromium: {chromium_path()}")
    except BrowserMissing as exc:
        print(f"grabtwin.view.browser: {exc}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m grabtwin.view.browser", description=__doc__.split("\n\n")[0])
    parser.add_argument("--install", action="store_true", help="apt-get install chromium when it is not on PATH")
    args = parser.parse_args(argv)
    if args.install:
        return install()
    try:
        print(chromium_path())
    except BrowserMissing as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
