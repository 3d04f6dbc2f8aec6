"""Screenshot a local HTML file with headless Chromium, to see a report page as a reader would.

    python -m mv_bench.report.page_check results/index.html out.png [--width 1280] [--height 2000]

Chromium runs offline-minded (no sync, component updates, background networking or QUIC)
with a fresh temporary profile that is deleted afterwards.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile

#: where Debian installs Chromium
DEFAULT_CHROMIUM = "/usr/bin/chromium"


class PageCheckError(Exception):
    """Chromium is missing, failed, or wrote no screenshot (one-line message)."""


def chromium_path() -> str | None:
    """The Chromium executable: /usr/bin/chromium, else ``chromium`` (or
    ``chromium-browser``) on PATH; None when there is none."""
    if os.access(DEFAULT_CHROMIUM, os.X_OK):
        return DEFAULT_CHROMIUM
    return shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(html_path: str, png_path: str, width: int = 1280, height: int = 2000, timeout: float = 90.0) -> str:
    """Render ``html_path`` at a ``width`` x ``height`` window and save a PNG at
    ``png_path``; returns the PNG's absolute path. :class:`PageCheckError` if Chromium is
    missing, exits with an error, runs past ``timeout`` seconds (it is killed with its
    child processes), or writes no PNG."""
    exe = chromium_path()
    if exe is None:
        raise PageCheckError(f"Chromium not found ({DEFAULT_CHROMIUM} or 'chromium' on PATH); install it to take "
                             "screenshots")
    html_path = os.path.abspath(html_path)
    if not os.path.isfile(html_path):
        raise PageCheckError(f"{html_path} does not exist")
    png_path = os.path.abspath(png_path)
    os.makedirs(os.path.dirname(png_path), exist_ok=True)
    if os.path.exists(png_path):
        os.remove(png_path)
    with tempfile.TemporaryDirectory(prefix="mv-bench-chromium-") as profile:
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--hide-scrollbars", f"--user-data-dir={profile}", f"--screenshot={png_path}",
               f"--window-size={int(width)},{int(height)}", "file://" + html_path]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            raise PageCheckError(f"Chromium took more than {timeout:g} s to screenshot {html_path}") from None
    if proc.returncode != 0 or not os.path.isfile(png_path) or os.path.getsize(png_path) == 0:
        tail = " ".join(err.strip().splitlines()[-2:]) if err else ""
        raise PageCheckError(f"Chromium (exit {proc.returncode}) wrote no screenshot of {html_path}: {tail}")
    return png_path


def main(argv=None) -> int:
    """The command line: screenshot HTML to PNG, print the PNG path; exit 2 on failure."""
    parser = argparse.ArgumentParser(prog="python -m mv_bench.report.page_check",
                                     description="Screenshot a local HTML file with headless Chromium")
    parser.add_argument("html", help="the HTML file")
    parser.add_argument("png", help="where to write the screenshot")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=2000)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        print(screenshot(args.html, args.png, args.width, args.height))
    except PageCheckError as err:
        print(f"page_check: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
