"""``mjfault view``: rerun's web viewer bound to 127.0.0.1, the recording rendered in headless
Chromium (not the loading screen), and everything it started stopped on exit."""

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.parse

import pytest

import mjfault

from mjfault.record import screenshot as chromium

NO_CHROMIUM = ("Debian's chromium is not installed: `make test` installs it with apt-get where it can "
               "(root, Debian); here it could not, so the viewer is not screenshot")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    run = mjfault.run("car-4ws-faults-apart-dry", plant="nominal")
    return run.write(tmp_path_factory.mktemp("view"))["rrd"]


def _start(args):
    proc = subprocess.Popen([sys.executable, "-m", "mjfault.cli", "view", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("rerun web viewer: http://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
    return proc, line.split(": ", 1)[1].strip()


def _ports(url):
    parsed = urllib.parse.urlparse(url)
    grpc = urllib.parse.urlparse(urllib.parse.parse_qs(parsed.query)["url"][0].replace("rerun+", ""))
    return parsed.port, grpc.port


def _closed(port):
    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) != 0


def test_view_serves_on_loopback_renders_and_stops(recording):
    """One recording, its default (summary) tab: Chromium's software rasteriser takes ~20 s on a
    quiet 2-core machine, ~80 s under load, so the residuals tab is screenshot only by
    docs/figures/make_figures.py (the tabs themselves: tests/test_recording_views.py)."""
    args = [str(recording), "--web", "--seconds", "300"]
    proc, url = _start(args)
    web, grpc = _ports(url)
    try:
        if chromium.chromium() is None:
            pytest.skip(NO_CHROMIUM)
        png = chromium.wait_for_render(url, timeout=120)
        assert chromium.rendered(png), "the page still shows rerun's loading screen"
    finally:
        proc.send_signal(signal.SIGTERM)  # (SIGINT, Ctrl-C, takes the same path)
        assert proc.wait(30) == 0
    deadline = time.monotonic() + 10
    while not (_closed(web) and _closed(grpc)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _closed(web) and _closed(grpc)  # the viewer it started is gone


def test_view_refuses_bad_input_in_one_line(recording, tmp_path):
    for args, needle, code in (([str(tmp_path / "missing.rrd")], "no such recording", 2),
                               ([str(recording), "--web", "--tab", "nope"], "tab 'nope'; this recording's tabs: summary", 2)):
        out = subprocess.run([sys.executable, "-m", "mjfault.cli", "view", *args], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == code and needle in out.stderr and len(out.stderr.strip().splitlines()) == 1, out


def test_the_docs_screenshot_command_renders_an_overlay(recording, tmp_path):
    """The command docs/figures is made with (``mjfault view A B --screenshot PNG``), on the
    nominal and MuJoCo runs of one scenario overlaid: it writes a PNG of the rendered recording
    (not rerun's loading screen) and stops everything it started."""
    if chromium.chromium() is None:
        pytest.skip(NO_CHROMIUM)
    mujoco = mjfault.run("car-4ws-faults-apart-dry", plant="mujoco").write(tmp_path)["rrd"]
    png, scratch = tmp_path / "overlay.png", tmp_path / "tmp"
    scratch.mkdir()
    out = subprocess.run([sys.executable, "-m", "mjfault.cli", "view", str(recording), str(mujoco),
                          "--screenshot", str(png)], capture_output=True, text=True, timeout=600,
                         env={**os.environ, "TMPDIR": str(scratch)})
    assert out.returncode == 0 and out.stdout.strip() == f"wrote {png}", out
    assert chromium.rendered(png.read_bytes())
    # the viewer (its command line names the overlay it was given) is gone, and so are its files
    assert subprocess.run(["pgrep", "-f", str(scratch)], capture_output=True).returncode == 1
    assert not list(scratch.iterdir())
    # and the Chromium it started (its profile is a short-named folder of its own) is gone too
    assert subprocess.run(["pgrep", "-f", "user-data-dir=[^ ]*mjfault-chromium-"], capture_output=True).returncode == 1
