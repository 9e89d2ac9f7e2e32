"""Screenshots of rerun's web viewer in headless Chromium (Debian's ``chromium``), through the
DevTools protocol over a pipe (``--remote-debugging-pipe``: no port, no websocket library):
``mjfault view --screenshot``, the viewer test and ``docs/figures/make_figures.py``. The page
is screenshot until it shows the recording, not rerun's loading screen (a fixed delay such as
Chromium's ``--virtual-time-budget`` captures the loading screen only)."""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time

CALL_TIMEOUT = 120.0  # [s] for one DevTools call (a screenshot takes ~1 s on the software rasteriser)
# Debian's /usr/bin/chromium is a shell script; the binary keeps the protocol's pipes open
CANDIDATES = ("/usr/lib/chromium/chromium", "chromium", "chromium-browser")


def chromium() -> str | None:
    for name in CANDIDATES:
        found = shutil.which(name) if not os.path.isabs(name) else (name if os.access(name, os.X_OK) else None)
        if found:
            return found
    return None


class Page:
    """One headless Chromium with one page at ``url``; ``screenshot()`` -> PNG bytes."""

    def __init__(self, url: str, size=(1600, 1000)):
        exe = chromium()
        if exe is None:
            raise FileNotFoundError("no chromium")
        # Chromium's sockets live in its temporary folder and a socket's path has at most 107
        # bytes: under a long TMPDIR (pytest's) it dies at start, so the profile stays short
        base = tempfile.gettempdir()
        self._profile = tempfile.mkdtemp(prefix="mjfault-chromium-",
                                         dir=base if len(base) <= 32 or not os.path.isdir("/tmp") else "/tmp")
        to_chrome, self._w = os.pipe()
        self._r, from_chrome = os.pipe()

        def fds():  # the protocol's pipes are the child's fds 3 (it reads) and 4 (it writes)
            for src, dst in ((to_chrome, 3), (from_chrome, 4)):
                if src != dst:
                    os.dup2(src, dst)
                else:
                    os.set_inheritable(dst, True)

        # its own temporary files inside the profile, so that close() removes them too
        self._log = os.path.join(self._profile, "stderr.log")
        try:
            with open(self._log, "wb") as log:
                self.process = subprocess.Popen(
                    [exe, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                     "--no-first-run", f"--window-size={size[0]},{size[1]}", "--remote-debugging-pipe",
                     f"--user-data-dir={self._profile}", "about:blank"],
                    preexec_fn=fds, close_fds=False, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    stderr=log, start_new_session=True, env={**os.environ, "TMPDIR": self._profile})
        except BaseException:
            for fd in (to_chrome, self._w, self._r, from_chrome):
                os.close(fd)
            shutil.rmtree(self._profile, ignore_errors=True)
            raise
        os.close(to_chrome)
        os.close(from_chrome)
        self._buf, self._id = b"", 0
        try:
            target = self._call("Target.createTarget", {"url": url})["targetId"]
            self._session = self._call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        except BaseException:
            self.close()
            raise

    def _call(self, method: str, params: dict, session: str | None = None) -> dict:
        self._id += 1
        message = {"id": self._id, "method": method, "params": params}
        if session:
            message["sessionId"] = session
        os.write(self._w, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"chromium: {method}: {reply['error']}")
                    return reply["result"]
            # a Chromium that stops answering is given up on, not waited for forever
            if not select.select([self._r], [], [], CALL_TIMEOUT)[0]:
                raise RuntimeError(f"chromium did not answer {method} within {CALL_TIMEOUT:g} s")
            chunk = os.read(self._r, 1 << 16)
            if not chunk:
                raise RuntimeError(f"chromium closed its protocol pipe ({self._last_words()})")
            self._buf += chunk

    def _last_words(self) -> str:
        try:
            with open(self._log, "rb") as f:
                lines = [ln for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
        except OSError:
            lines = []
        return f"its last message: {lines[-1].strip()}" if lines else "no message"

    def screenshot(self) -> bytes:
        return base64.b64decode(self._call("Page.captureScreenshot", {"format": "png"}, self._session)["data"])

    def close(self) -> None:
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass
        for sig in (15, 9):  # the process group: Chromium's helpers too
            try:
                os.killpg(self.process.pid, sig)
            except ProcessLookupError:  # (gone already)
                break
            try:
                self.process.wait(10)
                break
            except subprocess.TimeoutExpired:
                continue
        shutil.rmtree(self._profile, ignore_errors=True)


def rendered(png: bytes) -> bool:
    """Whether a screenshot of rerun's web viewer shows a recording, not its loading screen: the
    loading screen is a dark page with one line of text; the viewer with plots is light, with
    many colours, and lines in the series' colours (:mod:`mjfault.style`: the thresholds' red,
    the first observer's blue, the measured cyan; every tab has one of them)."""
    import io

    import matplotlib.image as mpimg
    import numpy as np

    from mjfault.style import MEASURED, OBSERVER_COLOURS, THRESHOLD

    image = (mpimg.imread(io.BytesIO(png), format="png")[..., :3] * 255).round().astype(int)
    colours = len(np.unique(image.reshape(-1, 3), axis=0))
    drawn = sum(int(np.all(np.abs(image - np.array(c)) <= 12, axis=-1).sum())
                for c in (THRESHOLD, OBSERVER_COLOURS[0], MEASURED))
    return image.mean() > 100 and colours > 500 and drawn > 200


def wait_for_render(url: str, out: str | None = None, timeout: float = 120.0, size=(1600, 1000)) -> bytes:
    """Screenshots every 2 s until the viewer shows the recording (or the last one at ``timeout``).
    A Chromium that dies while starting (it has, under load) is started once more."""
    try:
        page = Page(url, size)
    except RuntimeError:
        page = Page(url, size)
    try:
        deadline = time.monotonic() + timeout
        while True:
            time.sleep(2.0)
            png = page.screenshot()
            if rendered(png) or time.monotonic() > deadline:
                break
        time.sleep(2.0)  # the frame after the first that shows data: plots finish drawing
        png = page.screenshot() if rendered(png) else png
    finally:
        page.close()
    if out:
        with open(out, "wb") as f:
            f.write(png)
    return png
