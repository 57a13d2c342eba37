#!/usr/bin/env python3
"""The analysis report of a study folder, opened in headless Chromium (Debian's `chromium`,
driven over the DevTools protocol with websocket-client from PyPI).

    python3 check_report.py HOLOSPRAY_BIN STUDY_DIR WORKDIR [SHOTS_DIR]

Runs `holospray analyse STUDY_DIR`, opens STUDY_DIR/analysis/report.html and checks, from the
page itself: every figure the report names is there and decoded by the browser (its image's
natural size is the PNG's), the three time bases side by side, a statistics section per metric
of stats.json, what was left out, the command and version. Then the same on two folders made
from the study's trials.csv that say less: one mode only, and one participant only (the report
is written, and says what is missing). With SHOTS_DIR, screenshots of the report's top, its
time bases and its fig. 8 are written there.
"""
import base64
import csv
import io
import json
import os
import shutil
import subprocess
import sys
import time
import urllib.request

import websocket
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check_webxr import free_port  # noqa: E402


def fail(msg):
    print(f"check_report: {msg}", file=sys.stderr)
    sys.exit(1)


class Browser:
    def __init__(self, work):
        self.port = free_port()
        self.proc = subprocess.Popen(
            ["chromium", "--headless=new", "--no-sandbox", "--window-size=1200,900",
             "--allow-file-access-from-files", f"--remote-debugging-port={self.port}",
             f"--user-data-dir={os.path.join(work, 'chromium-profile')}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=open(os.path.join(work, "chromium.log"), "w"))
        target = None
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json") as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    target = pages[0]["webSocketDebuggerUrl"]
                    break
            except OSError:
                pass
            time.sleep(0.2)
        if not target:
            fail("Chromium's DevTools never answered")
        self.ws = websocket.create_connection(target, timeout=60, suppress_origin=True)
        self.ids = iter(range(1, 10**6))
        self.call("Page.enable")

    def call(self, method, **params):
        i = next(self.ids)
        self.ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            m = json.loads(self.ws.recv())
            if m.get("id") == i:
                if "error" in m:
                    fail(f"{method}: {m['error']}")
                return m["result"]

    def eval(self, expression):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return r["result"].get("value")

    def open(self, path):
        self.call("Page.navigate", url="file://" + os.path.abspath(path))
        for _ in range(200):
            if self.eval("document.readyState") == "complete" and \
                    self.eval("Array.from(document.images).every(i => i.complete)"):
                return
            time.sleep(0.1)
        fail(f"{path} did not finish loading")

    def shot(self, path, selector, height=900):
        """A screenshot of the page from the element's top, `height` pixels of it."""
        top = self.eval(f"document.querySelector({json.dumps(selector)})"
                        ".getBoundingClientRect().top + window.scrollY")
        width = self.eval("document.documentElement.scrollWidth")
        data = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                         clip={"x": 0, "y": max(0, top - 10), "width": width,
                               "height": height, "scale": 1})["data"]
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))

    def close(self):
        self.ws.close()
        self.proc.terminate()
        self.proc.wait(timeout=20)


def analyse(binary, folder, *extra):
    run = subprocess.run([binary, "analyse", folder, *extra], capture_output=True, text=True)
    if run.returncode != 0:
        fail(f"analyse {folder}: exit {run.returncode}: {run.stderr}")
    return run.stdout


def page_facts(browser):
    return json.loads(browser.eval("""JSON.stringify({
        figures: Array.from(document.querySelectorAll('figure')).map(f => f.id),
        images: Array.from(document.images).map(i => [i.closest('figure').id,
                                                      i.naturalWidth, i.naturalHeight]),
        metrics: Array.from(document.querySelectorAll('h3[id]')).map(h => h.id),
        text: document.body.innerText})"""))


def check_full(binary, study, browser, shots):
    said = analyse(binary, study)
    out = os.path.join(study, "analysis")
    report = os.path.join(out, "report.html")
    browser.open(report)
    facts = page_facts(browser)
    with open(os.path.join(out, "stats.json")) as f:
        stats = json.load(f)
    wanted = ["fig6_time_10_90_final_coverage", "fig6_time_10_90_max_score",
              "fig6_time_10_90_final_score", "fig7_mse_bbox"]
    if os.path.isdir(os.path.join(study, "trials")):
        wanted.append("fig8_typical")
    with open(os.path.join(study, "trials.csv")) as f:
        if any(r["tlx_weighted"] for r in csv.DictReader(f)):
            wanted += ["fig5a_tlx_weighted", "fig5b_tlx_weights"]
    for fig in wanted:
        if fig not in facts["figures"]:
            fail(f"{report} lacks {fig}: it has {facts['figures']}")
        png = Image.open(os.path.join(out, fig + ".png"))
        shown = [i for i in facts["images"] if i[0] == fig]
        if shown != [[fig, png.width, png.height]]:
            fail(f"{fig}: the browser decoded {shown}, the file is {png.size}")
    if sorted(facts["metrics"]) != sorted(stats["metrics"]):
        fail(f"statistics sections {facts['metrics']} against stats.json's {list(stats['metrics'])}")
    text = facts["text"]
    with open(os.path.join(study, "trials.csv")) as f:
        people = {r["participant"] for r in csv.DictReader(f)}
    musts = ["The three time bases side by side", "final-coverage (chosen)", "max-score",
             "final-score", "Left out, and what is missing", "holospray analyse"]
    # A Friedman test needs two participants at least.
    for must in musts + (["Friedman χ²(2)"] if len(people) > 1 else []):
        if must not in text:
            fail(f"the report does not say {must!r}")
    print(f"check_report: {report}: {len(facts['figures'])} figures decoded by Chromium "
          f"({', '.join(facts['figures'])}), {len(facts['metrics'])} metrics' statistics")
    print("  " + said.strip().splitlines()[-1])
    if shots:
        os.makedirs(shots, exist_ok=True)
        browser.shot(os.path.join(shots, "report-top.png"), "h1", 900)
        browser.shot(os.path.join(shots, "report-time-bases.png"), "h3", 760)
        if "fig8_typical" in wanted:
            browser.shot(os.path.join(shots, "report-fig8.png"), "#fig8_typical", 1100)
        print(f"  screenshots in {shots}")


def check_partial(binary, study, work, browser):
    with open(os.path.join(study, "trials.csv")) as f:
        rows = list(csv.DictReader(f))
        header = list(rows[0].keys())
    cases = {
        "one-mode": ([r for r in rows if r["mode"] == "manual"], "only one mode"),
        "one-participant": ([r for r in rows if r["participant"] == "1"], "one participant"),
    }
    for name, (keep, says) in cases.items():
        folder = os.path.join(work, name)
        shutil.rmtree(folder, ignore_errors=True)
        os.makedirs(folder)
        with open(os.path.join(folder, "trials.csv"), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=header, lineterminator="\n")
            w.writeheader()
            w.writerows(keep)
        analyse(binary, folder)
        browser.open(os.path.join(folder, "analysis", "report.html"))
        facts = page_facts(browser)
        if says not in facts["text"] or "Fig. 8 (typical dose maps): no recordings" not in facts["text"]:
            fail(f"{name}: the report does not say {says!r} and that fig. 8 lacks recordings")
        bad = [i for i in facts["images"] if i[1] == 0]
        if bad or not facts["images"]:
            fail(f"{name}: figures not decoded: {facts['images']}")
        print(f"check_report: {name}: the report is written and says {says!r}, "
              f"{len(facts['images'])} figures")


def main():
    binary, study, work = sys.argv[1:4]
    shots = sys.argv[4] if len(sys.argv) > 4 else None
    os.makedirs(work, exist_ok=True)
    browser = Browser(work)
    try:
        check_full(binary, study, browser, shots)
        check_partial(binary, study, work, browser)
    finally:
        browser.close()


if __name__ == "__main__":
    main()
