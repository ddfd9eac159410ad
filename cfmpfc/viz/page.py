"""Checks on an exported meshcat page: what scene it embeds, and what a browser shows.

meshcat's ``static_html`` inlines its JS and replays the scene from base64 msgpack
``data:`` URLs, so object paths are not greppable text; :func:`embedded_commands`
decodes them. :func:`screenshot` renders the page in headless Chromium (software
WebGL, no network features, a throw-away profile) for tests and for ``--screenshot``.
"""
from __future__ import annotations

import base64
import os
import pathlib
import re
import shutil
import signal
import subprocess
import tempfile

import umsgpack

_COMMAND = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)')
_BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def embedded_commands(html: str) -> list[dict]:
    """The meshcat commands (``type``, ``path``, ...) replayed by an exported page."""
    return [umsgpack.unpackb(base64.b64decode(m)) for m in _COMMAND.findall(html)]


def embedded_paths(html: str) -> set[str]:
    """Scene paths that an exported page sets objects or transforms on."""
    return {c["path"] for c in embedded_commands(html) if c.get("path")}


def external_urls(html: str) -> list[str]:
    """http(s) URLs a page could fetch (XML namespace identifiers excluded)."""
    urls = re.findall(r"https?://[^\s\"'<>)]+", html)
    return [u for u in urls if not u.startswith("http://www.w3.org/")]


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome binary (``CFMPFC_CHROMIUM`` overrides), or None."""
    override = os.environ.get("CFMPFC_CHROMIUM")
    if override:
        return override if os.access(override, os.X_OK) else None
    for name in _BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(html_path, png_path, size=(800, 600), budget_ms: int = 8000,
               browser: str | None = None, timeout: float = 90.0) -> pathlib.Path:
    """Render the page file ``html_path`` headless into ``png_path``; RuntimeError with
    the browser's log if that fails.

    ``--virtual-time-budget`` lets the page's scripts and animation frames run before the
    capture, so WebGL has drawn the scene; SwiftShader stands in for a GPU. Only files:
    a live viewer gets its scene over a websocket, which virtual time does not wait for.
    """
    browser = browser or find_chromium()
    if browser is None:
        raise RuntimeError("no Chromium/Chrome browser found (apt-get install chromium)")
    target = pathlib.Path(html_path).resolve().as_uri()
    png_path = pathlib.Path(png_path).resolve()
    png_path.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="cfmpfc-chromium-") as profile:
        args = [browser, "--headless", "--no-sandbox", "--disable-gpu",
                "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                "--disable-quic", "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--disable-extensions",
                "--disable-default-apps", "--no-default-browser-check", "--mute-audio",
                f"--user-data-dir={profile}", f"--screenshot={png_path}",
                f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}",
                "--hide-scrollbars", target]
        # own session: on a hang, the browser and its helper processes go together
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
            err = f"(killed after {timeout:g} s)\n{err}"
    if not png_path.is_file():
        raise RuntimeError(f"{pathlib.Path(browser).name} wrote no screenshot (exit code "
                           f"{proc.returncode}):\n{err[-3000:]}")
    return png_path
