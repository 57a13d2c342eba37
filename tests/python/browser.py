"""Headless Chromium (Debian's `chromium`) driven over the DevTools protocol (websocket-client
from PyPI), for the WebXR page's tests: start it with a fresh profile, call the protocol,
evaluate in the page, close it.
"""
import base64, json, os, subprocess, time, urllib.request
import websocket


class Chromium:
    def __init__(self, work, devtools_port, size=(800, 600), extra=()):
        self.work = work
        os.makedirs(work, exist_ok=True)
        self.proc = subprocess.Popen(
            ["chromium", "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", f"--window-size={size[0]},{size[1]}",
             "--disable-background-networking", "--disable-component-update", "--no-first-run",
             f"--remote-debugging-port={devtools_port}",
             f"--user-data-dir={os.path.join(work, 'chromium-profile')}", *extra, "about:blank"],
            stdout=subprocess.DEVNULL, stderr=open(os.path.join(work, "chromium.log"), "w"))
        target = None
        for _ in range(150):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json") as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    target = pages[0]["webSocketDebuggerUrl"]
                    break
            except OSError:
                pass
            time.sleep(0.2)
        if not target:
            self.close()
            raise RuntimeError("Chromium's DevTools never answered")
        self.cdp = websocket.create_connection(target, timeout=60, suppress_origin=True)
        self.ids = iter(range(1, 10**9))

    def call(self, method, **params):
        i = next(self.ids)
        self.cdp.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            m = json.loads(self.cdp.recv())
            if m.get("id") == i:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m["result"]

    def eval(self, expression, gesture=False):
        """The value of `expression` in the page (awaited if it is a promise)."""
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                      awaitPromise=True, userGesture=gesture)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression[:60]}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def json(self, expression):
        v = self.eval(f"JSON.stringify({expression})")
        return json.loads(v) if v is not None else None

    def wait(self, expression, seconds, what):
        """Polls `expression` (JSON-able) until it is truthy; its last value otherwise."""
        end = time.monotonic() + seconds
        while True:
            v = self.json(expression)
            if v:
                return v
            if time.monotonic() > end:
                raise AssertionError(f"{what}: not within {seconds} s (last {v!r})")
            time.sleep(0.1)

    def screenshot(self):
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self):
        try:
            self.cdp.close()
        except Exception:
            pass
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def start_live(binary, work, args, env):
    """`holospray live ARGS` in `env`, its stderr in WORK/live.log, once it says its headset
    link is up: the process and what it said."""
    holo = subprocess.Popen(
        [binary, "live", *args], stdout=subprocess.PIPE,
        stderr=open(os.path.join(work, "live.log"), "w"), text=True, env=env)
    said = []
    while not said or "headset link" not in said[-1]:
        line = holo.stdout.readline()
        assert line, f"holospray did not start its link: {said!r}"
        said.append(line.strip())
    return holo, said
