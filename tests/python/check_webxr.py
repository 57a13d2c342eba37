#!/usr/bin/env python3
"""The built-in WebXR page against a running holospray, in a real browser: headless Chromium
(Debian's `chromium`), driven over the DevTools protocol (websocket-client from PyPI).

holospray runs `live --headset webxr` with a known token; Chromium opens the page with a
viewer pose in the URL, renders inline (no XR device), connects, receives the mesh and the
texel deltas, and sends its pose back every frame. Checked on both sides:
- the page: it joined, has the mannequin's mesh, texel messages with no gap in seq, poses
  sent; its screenshot shows the mannequin (the dry skin's white) and the target colours
  (the scale from blue to green);
- holospray: its headset_link.json has poses from the client, the last one equal to the URL's.

With --tls, holospray serves HTTPS/WSS (`--tls`: its self-signed certificate, made in a temp
config dir) on this machine's network address (loopback only if it has none), and Chromium
(told to accept the certificate) opens the plain http:// URL: it must be redirected to
https://, and the page must be a secure context there (what WebXR needs off loopback).

Usage: check_webxr.py HOLOSPRAY_BIN WORKDIR [--tls]
"""
import base64, io, json, os, signal, socket, subprocess, sys, time, urllib.request
import websocket
from PIL import Image

TOKEN = "ci-pairing-token"
POSE = [0.0, 1.2, 1.1, 0.0, 0.0, 0.0, 1.0]  # 1.1 m in front of the chest, looking at it (-Z)


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def network_ip():
    """This machine's address on its default route, or None (no packet is sent)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("192.0.2.1", 9))
        ip = s.getsockname()[0]
        return None if ip.startswith("127.") or ip == "0.0.0.0" else ip
    except OSError:
        return None
    finally:
        s.close()


def main():
    binary, work = sys.argv[1], sys.argv[2]
    tls = "--tls" in sys.argv[3:]
    os.makedirs(work, exist_ok=True)
    port, devtools = free_port(), free_port()
    host = (network_ip() or "127.0.0.1") if tls else "127.0.0.1"
    out = os.path.join(work, "live")
    env = dict(os.environ, XDG_CONFIG_HOME=os.path.join(work, "config"))
    holo = subprocess.Popen(
        [binary, "live", "--headset", "webxr", "--listen", f"{host}:{port}", "--token", TOKEN,
         "--duration", "60", "--no-record", "--out", out] + (["--tls"] if tls else []),
        stdout=subprocess.PIPE, stderr=open(os.path.join(work, "live.log"), "w"), text=True,
        env=env)
    said = []
    while not said or "headset link" not in said[-1]:
        line = holo.stdout.readline()
        assert line, f"holospray did not start its link: {said!r}"
        said.append(line.strip())
    print("holospray:", " | ".join(said))
    scheme = "https" if tls else "http"
    assert f"open {scheme}://{host}:{port}/#token={TOKEN}" in said[-1], said[-1]
    if tls:
        assert any("SHA-256 fingerprint" in s for s in said), said
        assert any("made a self-signed certificate" in s for s in said), said
    # The trial waits for the first headset: nothing runs while no page has joined.
    started = time.monotonic()
    time.sleep(2.0)
    with open(os.path.join(work, "live.log")) as f:
        log = f.read()
    assert "waiting for the headset" in log and "connected after" not in log, log
    chrome = subprocess.Popen(
        ["chromium", "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=800,600", f"--remote-debugging-port={devtools}",
         f"--user-data-dir={os.path.join(work, 'chromium-profile')}", "about:blank"]
        + (["--ignore-certificate-errors"] if tls else []),
        stdout=subprocess.DEVNULL, stderr=open(os.path.join(work, "chromium.log"), "w"))
    try:
        target = None
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json") as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    target = pages[0]["webSocketDebuggerUrl"]
                    break
            except OSError:
                pass
            time.sleep(0.2)
        assert target, "Chromium's DevTools never answered"
        cdp = websocket.create_connection(target, timeout=30, suppress_origin=True)
        ids = iter(range(1, 10**6))

        def call(method, **params):
            i = next(ids)
            cdp.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                m = json.loads(cdp.recv())
                if m.get("id") == i:
                    assert "error" not in m, m
                    return m["result"]

        # Over TLS too the plain http:// address: the server must send the browser on.
        url = f"http://{host}:{port}/#token={TOKEN}&pose=" + ",".join(map(str, POSE))
        call("Page.enable")
        call("Page.navigate", url=url)
        state = {}
        for _ in range(300):
            r = call("Runtime.evaluate", expression="JSON.stringify(window.holospray || {})",
                     returnByValue=True)
            state = json.loads(r["result"].get("value") or "{}")
            if state.get("joined") and state.get("mesh", 0) > 0 and state.get("seq", 0) >= 3 \
                    and state.get("posesSent", 0) >= 30:
                break
            time.sleep(0.1)
        print("page:", state)
        where = call("Runtime.evaluate", returnByValue=True, expression=
                     "JSON.stringify([location.href, window.isSecureContext, 'xr' in navigator])")
        href, secure, has_xr = json.loads(where["result"]["value"])
        print(f"page at {href.split('#')[0]}: secure context {secure}, navigator.xr {has_xr}")
        if tls:
            assert href.startswith(f"https://{host}:{port}/"), f"not redirected to https: {href}"
            assert f"token={TOKEN}" in href, "the fragment (token, pose) was lost on the redirect"
            assert secure, "the page over HTTPS is not a secure context"
        assert not state.get("closed"), f"the link closed: {state.get('closed')}"
        assert state.get("joined"), "the page never joined"
        assert state["mesh"] > 1000, f"mesh of {state['mesh']} vertices"
        assert state["seq"] >= 3 and state["gaps"] == 0, state
        assert state["posesSent"] >= 30, state
        shot = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
        with open(os.path.join(work, "webxr.png"), "wb") as f:
            f.write(shot)
        im = Image.open(io.BytesIO(shot)).convert("RGB")
        px = list(im.getdata())
        white = sum(all(c >= 250 for c in p) for p in px)
        # The target scale runs blue → green (→ red when overdosed): saturated, little red.
        target = sum(max(p) - min(p) > 60 and p[0] < 100 for p in px)
        print(f"screenshot {im.size}: {white} white px (mannequin), {target} target-coloured px")
        assert white > 5000, "no mannequin on the page"
        assert target > 1000, "no target colours on the page"
        cdp.close()
    finally:
        chrome.terminate()
        chrome.wait(timeout=20)
    # holospray finishes its trial and writes what the link saw.
    stopped = time.monotonic()
    holo.send_signal(signal.SIGINT)
    rest = holo.stdout.read()
    holo.wait(timeout=120)
    assert holo.returncode == 0, f"holospray exited with {holo.returncode}"
    # A QR code only for an address a headset can open (off loopback, over HTTPS).
    qr = any(c in rest for c in "█▀▄")
    reachable = tls and not host.startswith("127.")
    assert qr == reachable, f"QR code printed: {qr}, for {host} (tls {tls})"
    if not reachable:
        assert "for a headset on the network: --listen 0.0.0.0:" in rest, rest
    with open(os.path.join(work, "live.log")) as f:
        log = f.read()
    waited = float(log.split("the headset connected after ")[1].split(" s")[0])
    with open(os.path.join(out, "metrics.json")) as f:
        trial_s = json.load(f)["duration_s"]
    print(f"holospray waited {waited:.1f} s for the page; the trial ran {trial_s:.1f} s of the "
          f"{stopped - started:.1f} s after the link started")
    assert waited >= 2.0 and trial_s <= stopped - started - waited + 1.0, (waited, trial_s)
    with open(os.path.join(out, "headset_link.json")) as f:
        link = json.load(f)
    print("holospray:", {k: link[k] for k in ("poses_from_primary", "bytes_sent", "last_pose")})
    assert link["poses_from_primary"] >= 30, link["poses_from_primary"]
    last = link["last_pose"]
    for got, want in zip(last["p"] + last["q"], POSE):
        assert abs(got - want) < 1e-6, (last, POSE)
    assert link["bytes_sent"] > 256 * 256 * 3, "less than the first whole texture was sent"
    print("webxr: the page rendered the mannequin and its poses reached holospray")


if __name__ == "__main__":
    main()
