"""Screenshots of a web page in headless Chromium (Debian's ``chromium``), through the DevTools
protocol over a pipe (``--remote-debugging-pipe``: no port, no websocket library). Used by the
viewer test and by ``docs/figures/make_figures.py``."""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time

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
        self._profile = tempfile.mkdtemp(prefix="mjfault-chromium-")
        to_chrome, self._w = os.pipe()
        self._r, from_chrome = os.pipe()

        def fds():  # the protocol's pipes are the child's fds 3 (it reads) and 4 (it writes)
            for src, dst in ((to_chrome, 3), (from_chrome, 4)):
                if src != dst:
                    os.dup2(src, dst)
                else:
                    os.set_inheritable(dst, True)

        self.process = subprocess.Popen(
            [exe, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--no-first-run", f"--window-size={size[0]},{size[1]}", "--remote-debugging-pipe",
             f"--user-data-dir={self._profile}", "about:blank"],
            preexec_fn=fds, close_fds=False, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True)
        os.close(to_chrome)
        os.close(from_chrome)
        self._buf, self._id = b"", 0
        target = self._call("Target.createTarget", {"url": url})["targetId"]
        self._session = self._call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]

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
            chunk = os.read(self._r, 1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed its protocol pipe")
            self._buf += chunk

    def screenshot(self) -> bytes:
        return base64.b64decode(self._call("Page.captureScreenshot", {"format": "png"}, self._session)["data"])

    def close(self) -> None:
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.process.poll() is None:
            os.killpg(self.process.pid, 15)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, 9)
                self.process.wait(10)
        shutil.rmtree(self._profile, ignore_errors=True)


def rendered(png: bytes) -> bool:
    """Whether a screenshot of rerun's web viewer shows a recording, not its loading screen: the
    loading screen is a dark page with one line of text; the viewer with plots is light, with
    many colours and the threshold's red (mjfault.style.THRESHOLD) among them."""
    import io

    import matplotlib.image as mpimg
    import numpy as np

    image = (mpimg.imread(io.BytesIO(png), format="png")[..., :3] * 255).round().astype(int)
    colours = len(np.unique(image.reshape(-1, 3), axis=0))
    red = np.all(np.abs(image - np.array([214, 39, 40])) <= 12, axis=-1).sum()
    return image.mean() > 100 and colours > 500 and red > 50


def wait_for_render(url: str, out: str | None = None, timeout: float = 120.0, size=(1600, 1000)) -> bytes:
    """Screenshots every 2 s until the viewer shows the recording (or the last one at ``timeout``)."""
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
