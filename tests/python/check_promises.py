#!/usr/bin/env python3
"""Every output file a command's --help promises is there after a run of it.

Reads `HOLOSPRAY CMD --help`, takes each `DIR/<file>` it names, and checks that the file is in
one of the given folders (each made by a run of CMD). A file that is written only under a
condition must say so right after its name — "(unless …)" or "(with …)" — and may then be
absent. Names with a pattern in them (`*`, `…`, NN) are not checked.

Usage: check_promises.py HOLOSPRAY CMD DIR [DIR…]
"""
import os, re, subprocess, sys


def main():
    binary, cmd, dirs = sys.argv[1], sys.argv[2], sys.argv[3:]
    text = subprocess.run([binary, cmd, "--help"], capture_output=True, text=True, check=True).stdout
    text = " ".join(text.split())
    promised, conditional = [], []
    for m in re.finditer(r"DIR/([A-Za-z0-9_.\-]+)", text):
        name = m.group(1).rstrip(".,;:")
        if not name or any(c in name for c in "*…") or "NN" in name:
            continue
        if any(os.path.exists(os.path.join(d, name)) for d in dirs):
            promised.append(name)
        elif re.match(r"\s*\((unless|with)\b", text[m.end():m.end() + 40]):
            conditional.append(name)
        else:
            sys.exit(f"`holospray {cmd} --help` promises DIR/{name}, which none of {dirs} holds, "
                     "and names no condition for it")
    assert promised, f"`holospray {cmd} --help` promises no file that the runs wrote"
    print(f"{cmd} --help: {', '.join(sorted(set(promised)))} written"
          + (f"; {', '.join(sorted(set(conditional)))} conditional, not in this run" if conditional else ""))


if __name__ == "__main__":
    main()
