#!/usr/bin/env python3
"""Killing holospray closes the robot's valve within 100 ms, on the device's side.

The robot's firmware runs in `holospray-robot-emu` on a pseudo-terminal; holospray runs a
trial (`live`, the simulated participant spraying, the robot link on the emulator's pty) and
commands the valve every step. Once the valve has been open a while, the test SIGKILLs
holospray: no goodbye is sent, the port just closes. The emulator's log (CLOCK_MONOTONIC, the
same clock as time.monotonic() here) must show the valve shut by its heartbeat at most 100 ms
after the kill.

Usage: check_robot_kill.py HOLOSPRAY_BIN EMULATOR_BIN WORKDIR
"""
import json, os, queue, signal, subprocess, sys, threading, time


def reader(stream, q):
    for line in stream:
        try:
            q.put(json.loads(line))
        except ValueError:
            q.put({"event": "unreadable", "line": line})


def attempt(binary, emu_bin, work, n):
    emu = subprocess.Popen([emu_bin], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    events = queue.Queue()
    threading.Thread(target=reader, args=(emu.stdout, events), daemon=True).start()
    ready = events.get(timeout=10)
    assert ready["event"] == "ready", ready
    cfg = os.path.join(work, f"lab{n}.toml")
    with open(cfg, "w") as f:
        # A slow participant: long passes, the valve open for seconds at a time.
        f.write("[participant]\nspeed_m_per_s = [0.02, 0.02]\n\n")
        f.write(f'[lab.robot]\nport = "{ready["port"]}"\nbaud = 115200\n')
    holo = subprocess.Popen(
        [binary, "live", "--headset", "sim", "--config", cfg, "--no-record", "--duration", "60",
         "--out", os.path.join(work, f"live{n}")],
        stdout=open(os.path.join(work, f"live{n}.log"), "w"), stderr=subprocess.STDOUT)
    log = []
    t_kill = None
    try:
        deadline = time.monotonic() + 40
        opened_at = None
        while time.monotonic() < deadline:
            try:
                e = events.get(timeout=0.005)
                log.append(e)
                if e["event"] == "valve":
                    opened_at = e["mono"] if e["open"] else None
            except queue.Empty:
                pass
            if opened_at is not None and time.monotonic() - opened_at > 0.3:
                t_kill = time.monotonic()
                os.kill(holo.pid, signal.SIGKILL)
                break
        assert t_kill is not None, f"the valve never stayed open 0.3 s: {log[-5:]}"
        holo.wait(timeout=10)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            try:
                log.append(events.get(timeout=0.05))
            except queue.Empty:
                pass
    finally:
        if holo.poll() is None:
            holo.kill()
        emu.stdin.write("quit\n")
        emu.stdin.flush()
        emu.wait(timeout=10)
    valves = [e for e in log if e["event"] == "valve"]
    before = [e for e in valves if e["mono"] <= t_kill]
    after = [e for e in valves if e["mono"] > t_kill]
    if not before or before[-1]["open"] is not True:
        return None  # the participant shut it just before the kill: inconclusive, again
    stats = [e for e in log if e["event"] == "stats"]
    return t_kill, after, stats


def main():
    binary, emu_bin, work = sys.argv[1], sys.argv[2], sys.argv[3]
    os.makedirs(work, exist_ok=True)
    for n in range(3):
        got = attempt(binary, emu_bin, work, n)
        if got is not None:
            break
        print("the valve shut by command just before the kill: trying again")
    assert got is not None, "three inconclusive attempts"
    t_kill, after, stats = got
    assert after, "the valve never shut after the kill"
    shut = after[0]
    assert shut["open"] is False and shut["heartbeat"] is True, shut
    ms = (shut["mono"] - t_kill) * 1000
    commands = stats[-1]["commands"] if stats else 0
    print(f"robot: holospray killed with the valve open; the device shut it {ms:.1f} ms later "
          f"(heartbeat), after {commands} commands")
    assert ms <= 100.0, f"{ms:.1f} ms"
    assert commands > 100, commands


if __name__ == "__main__":
    main()
