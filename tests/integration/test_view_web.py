"""``navpatch view --web`` in a browser: the view joins a loopback router, a costmap with a lethal
block and a heartbeat are published, and Debian's headless Chromium (software rendering:
SwiftShader through ANGLE, no GPU) loads the printed address of Rerun's web viewer. Screenshots
are taken over the Chrome DevTools protocol until the map panel (the left part of the window)
shows the lethal cells in the RViz costmap colour (magenta); the last one is kept as
``web.png`` in the test's folder.

Skipped only where no ``chromium`` is installed (a system package, not a Python extra).
"""

from __future__ import annotations

import base64
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh
from testkit import matched, poll

from navpatch.launcher import free_port
from navpatch.shared.codec import encode
from navpatch.shared.grid import GridSpec
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap
from navpatch.shared.zenoh_bus import ZenohSettings

pytestmark = pytest.mark.integration
NAVPATCH = str(Path(sys.executable).with_name("navpatch"))
CHROMIUM = shutil.which("chromium")
CHROMIUM_FLAGS = [
    "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--window-size=1600,1000",
]  # fmt: skip
K = Keys("robot0")


@contextmanager
def devtools(profile: Path):
    """Headless Chromium on a blank page, and a ``call(method, **params)`` on its page."""
    from websockets.sync.client import connect

    cmd = [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0"]
    proc = subprocess.Popen([*cmd, "about:blank"], stderr=subprocess.DEVNULL)
    try:
        port_file = profile / "DevToolsActivePort"
        assert poll(lambda: port_file.exists() and port_file.read_text().strip(), 30)
        port = port_file.read_text().split()[0]
        pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        url = next(p["webSocketDebuggerUrl"] for p in pages if p["type"] == "page")
        with connect(url, max_size=None) as ws:
            ids = iter(range(1, 1_000_000))

            def call(method: str, **params):
                n = next(ids)
                ws.send(json.dumps({"id": n, "method": method, "params": params}))
                while (reply := json.loads(ws.recv())).get("id") != n:
                    pass
                return reply.get("result", {})

            yield call
    finally:
        proc.terminate()
        proc.wait(10)


def lethal_pixels(png: bytes) -> int:
    """Magenta pixels (RViz costmap lethal, at the layer's 0.85 opacity) in the left half:
    the map panel."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    left = img[:, : img.shape[1] // 2].astype(int)
    b, g, r = left[..., 0], left[..., 1], left[..., 2]
    return int(((r > 200) & (b > 200) & (g < 170)).sum())


def costmap() -> Costmap:
    grid = GridSpec("map", 0.05, -2.0, -1.0, width=120, height=60)
    data = np.zeros(grid.shape, np.uint8)
    data[20:40, 30:90] = 254  # a lethal block, 3 m x 1 m
    return Costmap(stamp=1.0, frame_id="map", seq=0, grid=grid, data=data)


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (Debian: apt-get install chromium)")
def test_web_viewer_shows_the_map(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router_cfg = ZenohSettings(mode="router", connect=[], listen=[endpoint]).to_zenoh()
    web, grpc = free_port(), free_port()
    log = tmp_path / "view.log"
    with zenoh.open(router_cfg) as router, log.open("w") as err:
        cmd = [NAVPATCH, "view", "--web", "--connect", endpoint]
        view = subprocess.Popen(
            [*cmd, "--web-port", str(web), "--grpc-port", str(grpc)], stderr=err
        )
        try:
            assert poll(lambda: "web viewer: " in log.read_text(), 30), log.read_text()
            url = log.read_text().split("web viewer: ", 1)[1].split()[0]
            session = zenoh.open(ZenohSettings(connect=[endpoint]).to_zenoh())
            try:
                import asyncio

                asyncio.run(matched(session, [K.heartbeat("probe")], timeout_s=30))
                pub = session.declare_publisher(
                    K.costmap, congestion_control=zenoh.CongestionControl.BLOCK
                )
                pub.put(encode(costmap()))
                shots = []
                with devtools(Path(tempfile.mkdtemp(dir=tmp_path))) as call:
                    call("Page.enable")
                    call("Page.navigate", url=url)

                    def shows_map() -> bool:
                        shot = call("Page.captureScreenshot", format="png").get("data")
                        if shot is None:  # the page still loading
                            return False
                        shots.append(base64.b64decode(shot))
                        return lethal_pixels(shots[-1]) > 500

                    deadline = time.monotonic() + 50
                    while not shows_map() and time.monotonic() < deadline:
                        time.sleep(1.0)
                assert shots, "no screenshot came back"
                (tmp_path / "web.png").write_bytes(shots[-1])
                assert lethal_pixels(shots[-1]) > 500, f"no map in {tmp_path / 'web.png'}"
                pub.undeclare()
            finally:
                session.close()
        finally:
            view.send_signal(signal.SIGINT)
            view.wait(30)
    assert view.returncode == 0, log.read_text()
    _ = router
