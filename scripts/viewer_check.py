"""Open MCAP logs with the shipped layout in the real Foxglove Studio web app and check what a
user sees.

The app is Foxglove Studio 1.48.0 (the release Lichtblick forked from): its complete prebuilt web
app is in the npm package ``@foxglove/studio-base@1.48.0`` (``assets/``), which takes React 17
from the page (the UMD builds of ``react@17.0.2`` and ``react-dom@17.0.2``). ``scripts/setup.sh``
installs the three into ``.viewer/node_modules`` and Debian's ``chromium``. This script hosts the
app in a small page on a 127.0.0.1 server that answers HTTP Range requests (the app's remote-file
source refuses servers without them), opens it in headless chromium (WebGL through SwiftShader)
driven by Playwright with ``executable_path`` set to the system browser, opens the log by
``?ds=remote-file&ds.url=...``, imports the layout the way a user does (the app's layout menu,
"Import from file...", the file dialog answered by the driver), and checks, by the page's text
and by the screenshots' pixels:

* the robot is drawn in the 3D panel after opening, after pressing Play straight away (during and
  after playback) and after seeks to a quarter, the middle and the end of the timeline;
* every plot panel shows a curve, every panel has its layout title;
* the timeline shows the run's real date and the log's duration;
* the page reports no error (page errors, console errors, the app's problem list).

Usage: ``python3 scripts/viewer_check.py LOG.mcap [LOG.mcap ...] --out DIR`` (screenshots
``DIR/<log stem>_<step>.png``); exit 0 when every check passes, 1 when one fails (each failure one
line), 2 when the browser or the app is missing.
"""

from __future__ import annotations

import argparse
import http.server
import importlib.util
import json
import re
import shutil
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NODE_MODULES = ROOT / ".viewer" / "node_modules"
APP_ASSETS = NODE_MODULES / "@foxglove" / "studio-base" / "assets"
REACT = NODE_MODULES / "react" / "umd" / "react.production.min.js"
REACT_DOM = NODE_MODULES / "react-dom" / "umd" / "react-dom.production.min.js"
LAYOUT = ROOT / "foxglove" / "capaman.layout.json"
CHROMIUM_NAMES = ("chromium", "chromium-browser")
# WebGL in headless chromium without a GPU: ANGLE on SwiftShader (software)
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--no-sandbox"]
VIEWPORT = {"width": 1600, "height": 1000}
# The app opens files with window.showOpenFilePicker (the File System Access API), whose dialog
# Playwright cannot answer; this bridges it to an <input type=file> dialog, which it can.
FILE_PICKER_BRIDGE = """
window.showOpenFilePicker = (options) => new Promise((resolve, reject) => {
  const input = document.createElement("input");
  input.type = "file";
  input.multiple = Boolean(options && options.multiple);
  input.addEventListener("change", () => resolve([...input.files].map((file) =>
    ({kind: "file", name: file.name, getFile: async () => file}))));
  input.addEventListener("cancel", () => reject(new DOMException("cancelled", "AbortError")));
  input.click();
});
"""

HOST_PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>Foxglove Studio 1.48.0 (capaman viewer check)</title>
<style>html, body, #root { margin: 0; width: 100%; height: 100%; }</style>
<script src="/umd/react.js"></script>
<script src="/umd/react-dom.js"></script>
<script>window.react = window.React; window["react-dom"] = window.ReactDOM;</script>
<script src="/assets/index.js"></script>
</head><body><div id="root"></div>
<script>
(async () => {
  const app = self;  // the bundle's exports (webpack UMD on self)
  const values = {"colorScheme": "light", "timezone": "UTC"};
  const listeners = {};
  const appConfiguration = {
    get: (key) => values[key],
    set: async (key, value) => { values[key] = value; (listeners[key] || []).forEach((cb) => cb(value)); },
    addChangeListener: (key, cb) => { (listeners[key] = listeners[key] || []).push(cb); },
    removeChangeListener: (key, cb) => { listeners[key] = (listeners[key] || []).filter((c) => c !== cb); },
  };
  const layouts = new Map();  // in-memory layout storage (the app's own web build uses IndexedDB)
  const layoutStorage = {
    list: async (ns) => [...layouts.values()].filter((e) => e.ns === ns).map((e) => e.layout),
    get: async (ns, id) => layouts.get(ns + "/" + id)?.layout,
    put: async (ns, layout) => { layouts.set(ns + "/" + layout.id, {ns, layout}); return layout; },
    delete: async (ns, id) => { layouts.delete(ns + "/" + id); },
    importLayouts: async () => {},
    migrateUnnamespacedLayouts: async () => {},
  };
  await app.initI18n();
  const dataSources = [new app.RemoteDataSourceFactory(), new app.McapLocalDataSourceFactory()];
  ReactDOM.render(React.createElement(app.App, {
    deepLinks: [window.location.href], appConfiguration, dataSources, layoutStorage,
    extensionLoaders: [], enableGlobalCss: true,
  }), document.getElementById("root"));
})().catch((error) => { console.error("host page: " + error); });
</script></body></html>
"""


class _Handler(http.server.BaseHTTPRequestHandler):
    """GET and HEAD of the host page, the app's assets, React and the logs, with byte ranges."""

    routes: dict = {}

    def log_message(self, *args):
        pass

    def _resolve(self):
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            return HOST_PAGE.encode(), "text/html"
        if path == "/favicon.ico":
            return b"", "image/x-icon"
        if path in self.routes:
            return self.routes[path], None
        if path.startswith("/assets/"):
            candidate = (APP_ASSETS / path[len("/assets/") :]).resolve()
            if candidate.is_file() and APP_ASSETS.resolve() in candidate.parents:
                return candidate, None
        return None, None

    def _send(self, head_only: bool):
        body, kind = self._resolve()
        if body is None:
            self.send_error(404)
            return
        if isinstance(body, Path):
            suffix = body.suffix
            body = body.read_bytes()
            kind = {
                ".js": "application/javascript",
                ".wasm": "application/wasm",
                ".png": "image/png",
                ".ttf": "font/ttf",
                ".mcap": "application/octet-stream",
            }.get(suffix, "application/octet-stream")
        size = len(body)
        match = re.fullmatch(r"bytes=(\d*)-(\d*)", self.headers.get("Range", "") or "")
        if match and (match.group(1) or match.group(2)):
            if match.group(1):
                start = int(match.group(1))
                end = min(int(match.group(2)), size - 1) if match.group(2) else size - 1
            else:
                start, end = max(size - int(match.group(2)), 0), size - 1
            if start >= size or start > end:
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{size}")
                self.end_headers()
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
            body = body[start : end + 1]
        else:
            self.send_response(200)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Access-Control-Allow-Origin", "*")
        self.end_headers()
        if not head_only:
            self.wfile.write(body)

    def do_GET(self):
        self._send(False)

    def do_HEAD(self):
        self._send(True)


def serve(logs: dict) -> tuple[http.server.ThreadingHTTPServer, str]:
    """A 127.0.0.1 server on a free port: the host page, the app, React, and ``logs`` (URL path
    -> file path). Returns the server (running in a daemon thread) and its base URL."""
    handler = type("Handler", (_Handler,), {"routes": {"/umd/react.js": REACT, "/umd/react-dom.js": REACT_DOM, **logs}})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}"


def chromium() -> str | None:
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def missing() -> str | None:
    """Why the check cannot run here (one line), or None."""
    if chromium() is None:
        return "no chromium on PATH (scripts/setup.sh installs Debian's chromium)"
    for path in (APP_ASSETS / "index.js", REACT, REACT_DOM):
        if not path.is_file():
            return f"{path.relative_to(ROOT)} missing (scripts/setup.sh installs the viewer's npm packages)"
    if importlib.util.find_spec("playwright") is None:
        return "Playwright for Python missing (pip install -e '.[test]')"
    return None


# ----------------------------------------------------------------------------------- expectations
def layout_panels(layout: dict) -> dict:
    """{panel id: (title, [(path, colour), ...])} of a layout."""
    return {
        pid: (config.get("foxglovePanelTitle"), [(p["value"], p.get("color")) for p in config.get("paths", [])])
        for pid, config in layout["configById"].items()
    }


def expected_timeline(log: Path) -> tuple[str, str, float]:
    """(start date 'YYYY-MM-DD' UTC, duration as the app prints it 'H:MM:SS.mmm', duration s) of
    a log, from its own message times."""
    from mcap.reader import make_reader

    with log.open("rb") as stream:
        statistics = make_reader(stream).get_summary().statistics
    start, end = statistics.message_start_time, statistics.message_end_time
    seconds = (end - start) / 1e9
    date = datetime.fromtimestamp(start / 1e9, tz=UTC).strftime("%Y-%m-%d")
    whole, frac = divmod(round(seconds * 1000), 1000)
    return date, f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}.{frac:03d}", seconds


def _start_seconds(log: Path) -> float:
    """The log's first message time, in seconds since the epoch."""
    from mcap.reader import make_reader

    with log.open("rb") as stream:
        return make_reader(stream).get_summary().statistics.message_start_time / 1e9


def _time_of_day(text: str):
    """Seconds since midnight of the app's clock text ('5:32:17.752 AM UTC'), or None."""
    found = re.fullmatch(r"\s*(\d{1,2}):(\d\d):(\d\d(?:\.\d+)?) ([AP])M UTC\s*", text)
    if not found:
        return None
    hour = int(found.group(1)) % 12 + (12 if found.group(4) == "P" else 0)
    return hour * 3600 + int(found.group(2)) * 60 + float(found.group(3))


# ---------------------------------------------------------------------------------------- pixels
def _image(path: Path):
    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB")).astype(float)


def _crop(image, box: dict):
    x0, y0 = int(box["x"]), int(box["y"])
    return image[y0 : y0 + int(box["height"]), x0 : x0 + int(box["width"])]


def robot_pixels(image, box: dict) -> dict:
    """In the 3D panel's ``box``: the fraction of pixels drawn by the scene (the floor and the
    robot: neither the app's near-white background nor its grid lines), and the number of pixels
    of the cranks' orange (hue 5-30 degrees, saturated), which only the robot has."""
    import numpy as np

    rgb = _crop(image, box) / 255.0
    top, bottom = rgb.max(axis=2), rgb.min(axis=2)
    saturation = np.where(top > 0, (top - bottom) / np.maximum(top, 1e-9), 0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    background = (top > 0.88) & (saturation < 0.08)
    grid = (b > r + 0.15) & (b >= g)  # the grid's blue, anti-aliased over the background
    hue = (np.degrees(np.arctan2(np.sqrt(3) * (g - b), 2 * r - g - b)) + 360) % 360
    orange = (hue > 5) & (hue < 30) & (saturation > 0.45) & (top > 0.3)
    return {"scene_fraction": float(np.mean(~background & ~grid)), "orange_pixels": int(np.sum(orange))}


def _darken(colour: str, amount: float) -> tuple:
    """tinycolor's darken (HSL lightness - amount), which Foxglove 1.48 draws plot points in."""
    import colorsys

    r, g, b = (int(colour[i : i + 2], 16) / 255 for i in (1, 3, 5))
    h, lightness, s = colorsys.rgb_to_hls(r, g, b)
    return tuple(255 * v for v in colorsys.hls_to_rgb(h, max(0.0, lightness - amount), s))


def curve_pixels(image, box: dict, colour: str) -> tuple[int, float]:
    """(number of pixels, vertical extent as a fraction of the box's height) of a plot curve drawn
    in ``colour`` (its line) or in its darkened version (its points) inside the chart ``box``."""
    import numpy as np

    crop = _crop(image, box)
    found = np.zeros(crop.shape[:2], dtype=bool)
    for target in (_darken(colour, 0.0), _darken(colour, 0.30)):
        found |= np.abs(crop - np.array(target)).max(axis=2) < 40
    rows = np.nonzero(found.any(axis=1))[0]
    extent = float((rows[-1] - rows[0] + 1) / crop.shape[0]) if len(rows) else 0.0
    return int(found.sum()), extent


# ---------------------------------------------------------------------------------------- driver
ROBOT_SCENE_FRACTION = 0.25  # of the 3D panel; measured 0.6-0.8 with the robot, below 0.05 without
ROBOT_ORANGE_PIXELS = 300  # measured thousands with the robot at 1600x1000, none without
CURVE_PIXELS = 30  # pixels of a curve's colour in its chart
SEEKS = (("4_seek_quarter", 0.25), ("5_seek_middle", 0.5), ("6_seek_end", 0.98), ("7_seek_start", 0.01))
STEPS = ("1_opened", "2_playing", "3_played") + tuple(step for step, _ in SEEKS)  # the screenshots, in order


class Check:
    """One log in one browser page: screenshots ``out/<stem>_<step>.png`` and the failures found."""

    def __init__(self, page, out: Path, stem: str, layout: dict):
        self.page, self.out, self.stem = page, out, stem
        self.panels = layout_panels(layout)
        self.failures: list[str] = []
        self.shots: list[Path] = []
        self.measured: dict = {}

    def fail(self, text: str) -> None:
        self.failures.append(f"{self.stem}: {text}")

    def box(self, panel: str):
        return self.page.locator(f'[data-testid="panel-mouseenter-container {panel}"]').bounding_box()

    def shoot(self, step: str) -> Path:
        path = self.out / f"{self.stem}_{step}.png"
        self.page.screenshot(path=str(path))
        self.shots.append(path)
        return path

    def robot(self, step: str, settle: float = 1.5) -> None:
        """Screenshot ``step`` and check that the 3D panel draws the robot."""
        time.sleep(settle)
        image = _image(self.shoot(step))
        box = self.box("3D!capaman")
        if box is None:
            self.fail(f"{step}: no 3D panel")
            return
        seen = robot_pixels(image, {**box, "y": box["y"] + 30, "height": box["height"] - 30})  # below the title
        self.measured[step] = seen
        if seen["scene_fraction"] < ROBOT_SCENE_FRACTION or seen["orange_pixels"] < ROBOT_ORANGE_PIXELS:
            self.fail(
                f"{step}: the robot is not drawn (scene {seen['scene_fraction']:.2f} of the 3D panel, "
                f"{seen['orange_pixels']} crank pixels)"
            )

    def plots(self, step: str) -> None:
        """Every plot panel titled, showing each curve's colour in its chart, its legend outside the
        chart; the loop violation's curve spread over its own axis."""
        image = _image(self.out / f"{self.stem}_{step}.png")
        for panel, (title, paths) in self.panels.items():
            root = self.page.locator(f'[data-testid="panel-mouseenter-container {panel}"]')
            header = root.locator('[data-testid="mosaic-drag-handle"]')
            if not title or header.count() == 0 or header.first.inner_text().strip() != title:
                self.fail(
                    f"{panel}: title {header.first.inner_text().strip() if header.count() else None!r}, "
                    f"layout {title!r}"
                )
            if not paths:
                continue
            canvas = root.locator("canvas").first
            chart = canvas.bounding_box() if root.locator("canvas").count() else None
            if chart is None:
                self.fail(f"{panel}: no chart")
                continue
            text = root.inner_text()
            for value, colour in paths:
                label = self._label(panel, value)
                if label and label not in text:
                    self.fail(f"{panel}: legend lacks {label!r}")
                count, extent = curve_pixels(image, chart, colour)
                self.measured[f"{panel} {value}"] = (count, round(extent, 3))
                if count < CURVE_PIXELS and not self._covered(panel, value, paths, image, chart):
                    self.fail(f"{panel}: no curve of {value} ({colour}) in its chart ({count} pixels)")
                if "loop_violation" in value and extent < 0.2:
                    self.fail(f"{panel}: the loop violation is a flat line ({extent:.2f} of the axis height)")
            for legend in root.locator('input[type="checkbox"]').all():
                box = legend.bounding_box()
                if box and _overlap(box, chart):
                    self.fail(f"{panel}: a legend entry lies over the chart")
                    break

    def _label(self, panel: str, value: str):
        for path in LAYOUT_DATA["configById"][panel]["paths"]:
            if path["value"] == value:
                return path.get("label")
        return None

    def _covered(self, panel, value, paths, image, chart) -> bool:
        """Curves that agree lie on each other (the simulated torque under the analytic one, which
        the chart draws last): a curve counts as shown when another curve of its panel is drawn."""
        others = [colour for v, colour in paths if v != value]
        return any(curve_pixels(image, chart, colour)[0] >= CURVE_PIXELS for colour in others)


def _overlap(a: dict, b: dict) -> bool:
    return not (
        a["x"] + a["width"] <= b["x"]
        or b["x"] + b["width"] <= a["x"]
        or a["y"] + a["height"] <= b["y"]
        or b["y"] + b["height"] <= a["y"]
    )


LAYOUT_DATA: dict = {}


def scrub(page, fraction: float) -> None:
    """Click the timeline's scrubber at ``fraction`` of its length (a seek, as a user does)."""
    bar = page.evaluate("""() => {
      const play = document.querySelector('button[title="Play"], button[title="Pause"]');
      const bottom = play.getBoundingClientRect().top;
      // the scrubber: the widest element ending just above the play button's row
      let best = null;
      for (const el of document.querySelectorAll('div')) {
        const r = el.getBoundingClientRect();
        if (r.height >= 20 && r.height <= 40 && r.bottom <= bottom + 1 && r.bottom > bottom - 60
            && (!best || r.width > best.width)) best = {x: r.x, y: r.y, width: r.width, height: r.height};
      }
      return best;
    }""")
    page.mouse.click(bar["x"] + fraction * bar["width"], bar["y"] + bar["height"] / 2)
    page.mouse.move(200, 12)  # away from the timeline: its hover tooltip would hang over a chart


def check_log(browser, base: str, route: str, log: Path, out: Path, layout_file: Path) -> Check:
    """Open ``log`` (served at ``route``) in a fresh page, import the layout, play, seek; every
    check's failures in the returned :class:`Check`."""
    layout = json.loads(layout_file.read_text())
    LAYOUT_DATA.clear()
    LAYOUT_DATA.update(layout)
    context = browser.new_context(viewport=VIEWPORT, timezone_id="UTC")
    page = context.new_page()
    page.add_init_script(FILE_PICKER_BRIDGE)
    check = Check(page, out, log.stem, layout)
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(f"page error: {error}"))
    page.on("console", lambda message: message.type == "error" and errors.append(f"console error: {message.text}"))
    page.set_default_timeout(120_000)
    page.goto(f"{base}/?ds=remote-file&ds.url={base}{route}", wait_until="commit")
    # the data source sidebar: the log's start date and duration, its topics
    page.get_by_text("/capaman/joints").first.wait_for()
    date, duration, seconds = expected_timeline(log)
    sidebar = page.locator("body").inner_text()
    found = re.search(r"START TIME\s+(\d{4}-\d\d-\d\d)\s.*?DURATION\s+(\S+)", sidebar, re.S)
    check.measured["timeline"] = found.groups() if found else None
    if not found or found.groups() != (date, duration):
        check.fail(f"timeline shows {found.groups() if found else None}, the log starts {date} and lasts {duration}")
    page.get_by_text("Problems", exact=True).first.click()  # the sidebar's Problems tab
    time.sleep(0.5)
    if "No problems found" not in page.locator("body").inner_text():
        check.fail("the data source lists problems")
    # the layout, imported as a user does: Layouts, Import layout, the file dialog
    page.locator('button[title="Layouts"]').click()
    with page.expect_file_chooser() as chooser:
        page.locator('button[title="Import layout"]').click()
    chooser.value.set_files(str(layout_file))
    page.locator('[data-testid="panel-mouseenter-container 3D!capaman"]').wait_for()
    page.locator('button[title="Layouts"]').click()  # close the sidebar, as the layout fills the window
    # the app's one-time hint beside the 3D panel's settings button hangs over the next panel
    time.sleep(1.0)
    for dismiss in page.locator('button[aria-label="Dismiss"]').all():
        dismiss.click()
    check.robot("1_opened", settle=5.0)
    check.plots("1_opened")
    # Play straight away: during the playback and after it
    speed = float(layout.get("playbackConfig", {}).get("speed", 1.0))
    page.locator('button[title="Play"]').click()
    check.robot("2_playing", settle=min(1.0, 0.3 * seconds / speed))
    time.sleep(max(0.0, seconds / speed - 1.0) + 1.0)
    if page.locator('button[title="Pause"]').count():
        page.locator('button[title="Pause"]').click()
    check.robot("3_played")
    check.plots("3_played")
    start_s = _start_seconds(log)
    for step, fraction in SEEKS:
        scrub(page, fraction)
        check.robot(step)
        shown = page.locator('[data-testid="PlaybackTime-text"] input').input_value()
        at = _time_of_day(shown)
        expected = (start_s + fraction * seconds) % 86400
        check.measured[f"{step} time"] = shown
        if at is None or abs(at - expected) > 0.03 * seconds + 0.002:
            check.fail(
                f"{step}: the timeline shows {shown!r}, a seek to {fraction:.0%} is at "
                f"{expected - start_s % 86400:.3f} s after the start"
            )
    for error in errors:
        if "favicon" not in error:
            check.fail(error)
    context.close()
    return check


def run(logs: list[Path], out: Path, layout_file: Path = LAYOUT) -> list[Check]:
    """Check each log in a fresh page of one headless chromium; the checks, in order."""
    from playwright.sync_api import sync_playwright

    out.mkdir(parents=True, exist_ok=True)
    routes = {f"/logs/{i}/{log.name}": log for i, log in enumerate(logs)}
    server, base = serve(routes)
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium(), args=CHROMIUM_ARGS, headless=True)
            try:
                return [check_log(browser, base, route, log, out, layout_file) for route, log in routes.items()]
            finally:
                browser.close()
    finally:
        server.shutdown()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="+", type=Path, help="MCAP logs of 'capaman replay --log'")
    parser.add_argument("--out", type=Path, default=ROOT / "out-viewer", help="screenshot folder (default out-viewer)")
    parser.add_argument("--layout", type=Path, default=LAYOUT, help="layout file (default the shipped one)")
    args = parser.parse_args(argv)
    why = missing()
    if why:
        print(f"viewer_check: error: {why}", file=sys.stderr)
        return 2
    for log in args.logs:
        if not log.is_file():
            print(f"viewer_check: error: no log {log}", file=sys.stderr)
            return 2
    checks = run(args.logs, args.out, args.layout)
    for check in checks:
        print(f"{check.stem}: {len(check.shots)} screenshots in {args.out}; measured {json.dumps(check.measured)}")
        for failure in check.failures:
            print(f"FAIL {failure}")
    return 1 if any(check.failures for check in checks) else 0


if __name__ == "__main__":
    sys.exit(main())
