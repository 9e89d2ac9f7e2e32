"""Opening a recording in rerun's viewer (native, or the web viewer bound to 127.0.0.1)."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mjfault.errors import MjfaultError

from .blueprint import make_blueprint
from .layout import APPLICATION_ID, channels_of
from .reader import read_rrd
from .writer import recover_for


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@dataclass
class Viewer:
    """A rerun viewer started by :func:`view_recording`: ``url`` (the web viewer's, None for the
    native one), ``process``; :meth:`stop` ends it and everything it started."""

    process: Any
    url: str | None
    blueprint: Path | None = None

    def stop(self, timeout: float = 10.0) -> None:
        import signal
        import subprocess

        if self.process.poll() is None:
            for sig, wait in ((signal.SIGTERM, timeout), (signal.SIGKILL, timeout)):
                try:
                    os.killpg(self.process.pid, sig)  # the viewer's own process group
                except ProcessLookupError:
                    break
                try:
                    self.process.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if self.blueprint is not None:
            self.blueprint.unlink(missing_ok=True)


def view_recording(path: str | os.PathLike, *, web: bool | None = None, tab: str | None = None,
                   port: int | None = None, web_port: int | None = None) -> Viewer:
    """Open a recording in rerun's viewer: the native one where there is a display
    (``DISPLAY`` / ``WAYLAND_DISPLAY``), else (or with ``web=True``) the web viewer, its servers
    bound to 127.0.0.1. ``tab``: the blueprint's tab to open on (default ``summary``, the
    first). The recording is read and checked first (a bad file is one ConfigError)."""
    import subprocess

    path = Path(path)
    recover_for(path)
    run = read_rrd(path)
    if web is None:
        web = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    blueprint = None
    if tab is not None:
        opening = make_blueprint(channels_of(run.meta), run.meta, active_tab=tab)  # (a bad tab: before any file)
        fd, name = tempfile.mkstemp(prefix="mjfault-view-", suffix=".rbl")
        os.close(fd)
        blueprint = Path(name)
        opening.save(APPLICATION_ID, blueprint)
    command = [sys.executable, "-m", "rerun"]
    url = None
    if web:
        port, web_port = port or _free_port(), web_port or _free_port()
        command += ["--web-viewer", "--bind", "127.0.0.1", "--port", str(port),
                    "--web-viewer-port", str(web_port)]
        url = (f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{port}%2Fproxy")
    command += [str(path)] + ([str(blueprint)] if blueprint else [])
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    viewer = Viewer(process, url, blueprint)
    if url is not None:
        import urllib.request

        deadline = time.monotonic() + 30.0
        while True:  # the web server up before the URL is handed out
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2):
                    break
            except OSError:
                if process.poll() is not None or time.monotonic() > deadline:
                    viewer.stop()
                    raise MjfaultError(f"rerun's web viewer did not start (exit status {process.poll()})") from None
                time.sleep(0.2)
    return viewer
