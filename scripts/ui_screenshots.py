"""Screenshots of a running Dagster UI with headless Chromium (Chrome DevTools Protocol), to look at
what a user sees: the asset graph, a mission's metadata, its plots.

    python scripts/ui_screenshots.py --url http://127.0.0.1:3000 --out /tmp/screens \\
        --partition stryker-c21.fl-2005-d1 [--failed-partition <a failed mission's key>]

Needs Debian's ``chromium`` (``apt-get install -y chromium``) and ``websockets`` (installed with
dagster-webserver). Chromium runs with a new empty profile and no network but the UI's. Each shot
is a PNG in ``--out``; nothing is written anywhere else.
"""
from __future__ import annotations

import argparse
import asyncio
import base64
import json
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--mute-audio"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Browser:
    def __init__(self, width: int = 1600, height: int = 1000):
        self.width, self.height = width, height
        self.profile = tempfile.mkdtemp(prefix="chromium-profile-")
        self.port = _free_port()
        exe = shutil.which("chromium") or shutil.which("chromium-browser")
        if not exe:
            raise SystemExit("chromium not found: apt-get install -y chromium")
        self.proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={self.profile}",
                                      f"--remote-debugging-port={self.port}", f"--window-size={width},{height}",
                                      "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=2) as r:
                    pages = [p for p in json.loads(r.read()) if p["type"] == "page"]
                if pages:
                    self.ws_url = pages[0]["webSocketDebuggerUrl"]
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise SystemExit("chromium did not start")
            time.sleep(0.3)

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.profile, ignore_errors=True)


class Page:
    def __init__(self, ws):
        self.ws, self.n = ws, 0

    async def cmd(self, method: str, **params):
        self.n += 1
        mid = self.n
        await self.ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.recv())
            if msg.get("id") == mid:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    async def js(self, expr: str):
        r = await self.cmd("Runtime.evaluate", expression=expr, awaitPromise=True, returnByValue=True)
        return r.get("result", {}).get("value")

    async def wait_js(self, expr: str, timeout_s: float = 30) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if await self.js(expr):
                return True
            await asyncio.sleep(0.5)
        return False

    async def goto(self, url: str, ready_text: str | None = None, settle_s: float = 2.0):
        await self.cmd("Page.navigate", url=url)
        if ready_text:
            await self.wait_js(f"document.body && document.body.innerText.includes({json.dumps(ready_text)})")
        await asyncio.sleep(settle_s)

    async def shot(self, path: Path, full: bool = False, clip: dict | None = None):
        params = {"format": "png"}
        if full:
            h = await self.js("Math.max(document.body.scrollHeight, "
                              "...[...document.querySelectorAll('*')].map(e => e.scrollHeight))")
            params.update(captureBeyondViewport=True,
                          clip={"x": 0, "y": 0, "width": 1600, "height": min(int(h or 1000), 6000), "scale": 1})
        if clip:
            params.update(clip={**clip, "scale": 1})
        r = await self.cmd("Page.captureScreenshot", **params)
        path.write_bytes(base64.b64decode(r["data"]))
        print(path)


CLICK_TEXT = """(t => { const el = [...document.querySelectorAll('button, a, span, div')]
    .filter(e => e.children.length === 0 && e.innerText && e.innerText.trim() === t)[%d];
    if (!el) return false; el.scrollIntoView({block: 'center'}); el.click(); return true; })(%s)"""


CLICK_ROW = """(label => { const row = [...document.querySelectorAll('tr')].find(r => r.children.length >= 2
    && r.children[0].innerText.trim() === label); if (!row) return false;
    const el = [...row.querySelectorAll('*')].find(e => e.children.length === 0 && e.innerText
    && e.innerText.trim() === '[Show Markdown]'); if (!el) return false;
    el.scrollIntoView({block: 'center'}); el.click(); return true; })(%s)"""
CLICK_BUTTON = """(t => { const b = [...document.querySelectorAll('button, a')].find(e => e.innerText
    && e.innerText.trim() === t); if (!b) return false; b.click(); return true; })(%s)"""


async def run(url: str, out: Path, partition: str, width: int, height: int, failed: str | None = None):
    import websockets

    out.mkdir(parents=True, exist_ok=True)
    b = Browser(width, height)
    try:
        async with websockets.connect(b.ws_url, max_size=64 * 1024 * 1024) as ws:
            p = Page(ws)
            await p.cmd("Page.enable")
            await p.cmd("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                        mobile=False)
            # the asset graph of the mission group, and the whole lineage
            await p.goto(f"{url}/locations/mobility-power/asset-groups/mission", "gps_fixes", 6)
            await p.shot(out / "graph_mission_group.png")
            await p.goto(f"{url}/asset-groups", "mission", 6)
            await p.js(CLICK_TEXT % (0, json.dumps("Expand all")))
            await asyncio.sleep(3)
            await p.shot(out / "graph_lineage.png")
            # a mission's metadata: the summary's partition page, whole
            for asset in ("mission_summary", "power_1hz", "validation", "exceedance", "gps_fixes"):
                await p.goto(f"{url}/assets/{asset}?view=partitions&partition={partition}", "Metadata", 5)
                await p.shot(out / f"{asset}_partition.png", full=True)
            # the plots and the summary's preview, opened as the UI shows them ("Show Markdown" of
            # the metadata row with that label)
            for asset, label in (("power_1hz", "plot"), ("mission_summary", "route_map"), ("exceedance", "plot"),
                                 ("mission_summary", "preview")):
                await p.goto(f"{url}/assets/{asset}?view=partitions&partition={partition}", "Metadata", 5)
                if await p.js(CLICK_ROW % json.dumps(label)):
                    await asyncio.sleep(2)
                    await p.shot(out / f"{asset}_{label}.png")
            if failed:  # a failed partition: its banner, then its run's log ("View logs")
                await p.goto(f"{url}/assets/gps_fixes?view=partitions&partition={failed}", "failed", 5)
                await p.shot(out / "gps_fixes_failed_partition.png")
                if await p.js(CLICK_BUTTON % json.dumps("View logs")):
                    await asyncio.sleep(3)
                    await p.shot(out / "gps_fixes_failed_partition_logs.png")
            # the landing asset (refused folders), checks, the sensors
            await p.goto(f"{url}/assets/landing", "refused", 4)
            await p.shot(out / "landing_asset.png", full=True)
            await p.goto(f"{url}/assets/gps_fixes?view=checks", "has_valid_fix", 4)
            await p.shot(out / "gps_fixes_checks.png")
            await p.goto(f"{url}/automation", "landing_sensor", 4)
            await p.shot(out / "automation.png")
    finally:
        b.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:3000")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--partition", default="stryker-c21.fl-2005-d1")
    ap.add_argument("--failed-partition", help="a failed mission's partition key: its page and its run's log")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=1000)
    a = ap.parse_args(argv)
    asyncio.run(run(a.url.rstrip("/"), a.out, a.partition, a.width, a.height, a.failed_partition))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
