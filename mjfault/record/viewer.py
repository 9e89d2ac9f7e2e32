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
    native one), ``process``; :meth:`stop` ends it and everything it started, and removes the
    files it wrote."""

    process: Any
    url: str | None
    blueprint: Path | None = None
    overlay: Path | None = None  # the overlay recording written for this viewer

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
        for written in (self.blueprint, self.overlay):
            if written is not None:
                written.unlink(missing_ok=True)


def overlay_recording(paths: list[Path], out: Path, tab: str | None = None):
    """Write the overlay of the recordings ``paths`` (runs of one scenario: nominal against
    MuJoCo, seed against seed, knob level against level) to ``out``; returns its blueprint
    opening on ``tab``. Each recording is read and checked first; a mix of scenarios, too
    many runs or a bad tab is one ConfigError, before anything is written."""
    from mjfault.errors import ConfigError
    from mjfault.style import MAX_OVERLAY_RUNS

    from .writer import overlay_blueprint, overlay_labels, write_overlay

    if len(paths) > MAX_OVERLAY_RUNS:
        raise ConfigError(f"view: {len(paths)} recordings; an overlay takes 2..{MAX_OVERLAY_RUNS} "
                          "(the runs' shades are told apart up to that)")
    results = []
    for path in paths:
        recover_for(path)
        results.append(read_rrd(path).result)
    scenarios = {r.scenario for r in results}
    if len(scenarios) > 1:
        listed = ", ".join(f"{p} is {r.scenario!r}" for p, r in zip(paths, results))
        raise ConfigError(f"view: an overlay needs runs of one scenario; {listed}")
    labels = overlay_labels(results, [p.name.removesuffix(".rrd") for p in paths])
    opening = overlay_blueprint(results, labels, tab)
    write_overlay(results, out, labels, opening)
    return opening


def view_recording(path, *, web: bool | None = None, tab: str | None = None,
                   port: int | None = None, web_port: int | None = None) -> Viewer:
    """Open a recording in rerun's viewer: the native one where there is a display
    (``DISPLAY`` / ``WAYLAND_DISPLAY``), else (or with ``web=True``) the web viewer, its servers
    bound to 127.0.0.1. ``path``: one recording, or a list of recordings of one scenario to
    overlay in one view (:func:`overlay_recording`, into a temporary file that
    :meth:`Viewer.stop` removes). ``tab``: the blueprint's tab to open on (default
    ``summary``, the first). Recordings are read and checked first (a bad file or tab is one
    ConfigError, before any viewer starts)."""
    import subprocess

    paths = [Path(p) for p in path] if isinstance(path, (list, tuple)) else [Path(path)]
    if not paths:
        raise MjfaultError("view: no recording given")
    written: list[Path] = []  # removed on any failure (an interrupt too) before the viewer is handed out

    def scratch(prefix: str, suffix: str) -> Path:
        fd, name = tempfile.mkstemp(prefix=prefix, suffix=suffix)
        os.close(fd)
        written.append(Path(name))
        return written[-1]

    process = None
    try:
        if len(paths) > 1:
            path = scratch("mjfault-overlay-", ".rrd")
            opening = overlay_recording(paths, path, tab)
        else:
            path = paths[0]
            recover_for(path)
            run = read_rrd(path)
            opening = make_blueprint(channels_of(run.meta), run.meta, active_tab=tab)
        if web is None:
            web = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        # this version's blueprint, always: a recording written before a layout change opens in
        # the current layout too
        blueprint = scratch("mjfault-view-", ".rbl")
        opening.save(APPLICATION_ID, blueprint)
        command = [sys.executable, "-m", "rerun"]
        url = None
        if web:
            port, web_port = port or _free_port(), web_port or _free_port()
            command += ["--web-viewer", "--bind", "127.0.0.1", "--port", str(port),
                        "--web-viewer-port", str(web_port)]
            url = (f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{port}%2Fproxy")
        command += [str(path), str(blueprint)]
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, start_new_session=True)
        viewer = Viewer(process, url, blueprint, path if len(paths) > 1 else None)
        if url is not None:
            import urllib.request

            deadline = time.monotonic() + 30.0
            while True:  # the web server up before the URL is handed out
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2):
                        break
                except OSError:
                    if process.poll() is not None or time.monotonic() > deadline:
                        raise MjfaultError(f"rerun's web viewer did not start (exit status {process.poll()})") from None
                    time.sleep(0.2)
    except BaseException:
        if process is not None:
            Viewer(process, None).stop()
        for p in written:
            p.unlink(missing_ok=True)
        raise
    return viewer
