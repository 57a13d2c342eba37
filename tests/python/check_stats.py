"""Checks `holospray analyse`'s statistics against SciPy's on the same numbers.

    python3 check_stats.py HOLOSPRAY_BIN STUDY_DIR WORK_DIR

Runs `holospray analyse` on STUDY_DIR (a simulated study) and on two hand-made folders written
in WORK_DIR from STUDY_DIR's trials.csv header: one of 8 participants whose values, on one
decimal, tie and give zero differences (SciPy's sign-flip enumeration, and its exact
distribution where a pair has neither), one of 60 (its normal approximation, tie-corrected).
For every metric, over all patterns and per pattern, the participants' values are made from
trials.csv here as the analysis says (the mean of a mode's defined, scored trials; a
participant without every mode left out) and given to scipy.stats.friedmanchisquare and
scipy.stats.wilcoxon (its defaults); Holm's correction is applied to SciPy's p-values here.
Every statistic and p-value in DIR/analysis/stats.json must equal SciPy's to 1e-9 relative.
Bad input first: folders with no trials.csv, no scored trial, another version's columns are
refused (exit 2) with what to do and nothing written; one mode of one participant is analysed
and said to compare nothing. Exits non-zero, saying where, when one does not hold.
"""

import csv
import json
import math
import os
import random
import subprocess
import sys

import numpy as np
from scipy import stats

BIN, STUDY, WORK = sys.argv[1:4]
MODES = ["manual", "semi_auto", "auto"]
PER_MODE = {"tlx_weighted", "tlx_raw"}
REL = 1e-9
checked = {"friedman": 0, "wilcoxon": 0, "holm": 0}
methods = set()


def fail(why):
    print(f"check_stats: {why}", file=sys.stderr)
    sys.exit(1)


def same(a, b, where):
    if a is None or b is None or (isinstance(b, float) and math.isnan(b)):
        ok = (a is None) and (b is None or math.isnan(b))
    else:
        ok = abs(a - b) <= REL * max(abs(a), abs(b)) or a == b
    if not ok:
        fail(f"{where}: holospray {a!r}, SciPy {b!r}")


def scored(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return [r for r in rows if r["practice"] == "false" and r["superseded"] == "false"
            and r["stop_reason"] != "interrupted"]


def values(rows, metric, modes):
    """Per participant with every mode, the means in mode order (summed in the file's order)."""
    sums = {}
    order = []
    for r in rows:
        if r["mode"] not in modes:
            continue
        p = r["participant"]
        if p not in sums:
            sums[p] = {m: [0.0, 0] for m in modes}
            order.append(p)
        if r[metric] != "":
            v = float(r[metric])
            if math.isfinite(v):
                cell = sums[p][r["mode"]]
                cell[0] += v
                cell[1] += 1
    out = []
    for p in order:
        if all(sums[p][m][1] > 0 for m in modes):
            out.append([sums[p][m][0] / sums[p][m][1] for m in modes])
    return out


def holm(ps):
    order = sorted(range(len(ps)), key=lambda i: ps[i])
    out, running = [0.0] * len(ps), 0.0
    for j, i in enumerate(order):
        running = max(running, min(1.0, (len(ps) - j) * ps[i]))
        out[i] = running
    return out


def check_comparison(got, rows, metric, modes, where):
    table = values(rows, metric, modes)
    if len(modes) >= 3 and table:
        f = got["friedman"]
        if f is None:
            fail(f"{where}: no Friedman test, SciPy has one")
        cols = [np.array([v[i] for v in table]) for i in range(len(modes))]
        with np.errstate(all="ignore"):
            ref = stats.friedmanchisquare(*cols)
        same(f["statistic"], float(ref.statistic), f"{where} Friedman statistic")
        same(f["p"], float(ref.pvalue), f"{where} Friedman p")
        if f["n"] != len(table) or f["df"] != len(modes) - 1:
            fail(f"{where}: Friedman n {f['n']} df {f['df']}, not {len(table)} and {len(modes) - 1}")
        checked["friedman"] += 1
    pairs = [(i, j) for i in range(len(modes)) for j in range(i + 1, len(modes))] if table else []
    if len(got["pairwise"]) != len(pairs):
        fail(f"{where}: {len(got['pairwise'])} pairs, not {len(pairs)}")
    ref_p = []
    for w, (i, j) in zip(got["pairwise"], pairs):
        if (w["a"], w["b"]) != (modes[i], modes[j]):
            fail(f"{where}: pair {w['a']}–{w['b']}, not {modes[i]}–{modes[j]}")
        x = np.array([v[i] for v in table])
        y = np.array([v[j] for v in table])
        with np.errstate(all="ignore"):
            ref = stats.wilcoxon(x, y)
        d = x - y
        nz = d[d != 0]
        ties = len(np.unique(np.abs(nz))) < len(nz)
        methods.add("exact" if len(d) <= 50 and not ties and len(nz) == len(d)
                    else "permutation" if len(d) <= 13 else "normal")
        same(w["statistic"], float(ref.statistic), f"{where} {w['a']}–{w['b']} statistic")
        same(w["p"], float(ref.pvalue), f"{where} {w['a']}–{w['b']} p")
        ref_p.append(float(ref.pvalue))
        checked["wilcoxon"] += 1
    for w, p in zip(got["pairwise"], holm(ref_p) if ref_p else []):
        same(w["p_holm"], p, f"{where} {w['a']}–{w['b']} Holm")
        checked["holm"] += 1


def check(folder):
    run = subprocess.run([BIN, "analyse", folder], capture_output=True, text=True)
    if run.returncode != 0:
        fail(f"analyse {folder} failed: {run.stderr}")
    with open(os.path.join(folder, "analysis", "stats.json")) as f:
        got = json.load(f)
    rows = scored(os.path.join(folder, "trials.csv"))
    found = {r["mode"] for r in rows}
    modes = [m for m in MODES if m in found] + sorted(found - set(MODES))
    for metric, m in got["metrics"].items():
        check_comparison(m["all"], rows, metric, modes, f"{folder} {metric} all")
        patterns = sorted({r["pattern"] for r in rows}) if metric not in PER_MODE else []
        if sorted(m["by_pattern"]) != patterns:
            fail(f"{folder} {metric}: patterns {sorted(m['by_pattern'])}, not {patterns}")
        for p in patterns:
            of = [r for r in rows if r["pattern"] == p]
            check_comparison(m["by_pattern"][p], of, metric, modes, f"{folder} {metric} {p}")


def hand_made(name, participants, seed):
    """A folder whose trials.csv has STUDY's header and values on one decimal: ties, zeros."""
    folder = os.path.join(WORK, name)
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(STUDY, "trials.csv")) as f:
        header = next(csv.reader(f))
    rng = random.Random(seed)
    metrics = ["mse_bbox", "time_10_90_final_coverage_s", "final_score", "coverage", "tlx_weighted"]
    with open(os.path.join(folder, "trials.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header, lineterminator="\n")
        w.writeheader()
        for p in range(1, participants + 1):
            base = {m: rng.choice([0.1, 0.2, 0.3]) for m in metrics}
            for mode in MODES:
                for pattern in ["area", "strips", "islands"]:
                    row = {c: "" for c in header}
                    row.update(participant=p, mode=mode, pattern=pattern, round=1, order=1,
                               trial=1, seed=1, stop_reason="participant_done",
                               practice="false", superseded="false")
                    for m in metrics:
                        # Often equal across modes (zero differences), often tied in size.
                        row[m] = f"{base[m] + rng.choice([0.0, 0.0, 0.1, -0.1, 0.2]):.1f}"
                    # A metric undefined now and then, as the 10→90 % time is.
                    if rng.random() < 0.05:
                        row["time_10_90_final_coverage_s"] = ""
                    w.writerow(row)
    return folder


def bad_input():
    """A folder with no trials.csv, one with no scored trial, one of another version: refused
    with what to do; one mode of one participant: analysed, and said to compare nothing."""
    with open(os.path.join(STUDY, "trials.csv")) as f:
        lines = f.read().splitlines()
    cases = {
        "none": (None, "give the folder of a `holospray study`"),
        "header": ([lines[0]], "no scored trial"),
        "old": ([",".join(l.split(",")[:20]) for l in lines], "not those of this version"),
    }
    for name, (content, says) in cases.items():
        folder = os.path.join(WORK, "bad-" + name)
        os.makedirs(folder, exist_ok=True)
        if content is not None:
            with open(os.path.join(folder, "trials.csv"), "w") as f:
                f.write("\n".join(content) + "\n")
        run = subprocess.run([BIN, "analyse", folder], capture_output=True, text=True)
        if run.returncode != 2 or says not in run.stderr:
            fail(f"{name}: exit {run.returncode}, {run.stderr!r} (wanted 2 and {says!r})")
        if os.path.exists(os.path.join(folder, "analysis")):
            fail(f"{name}: refused, yet wrote {folder}/analysis")
    one = os.path.join(WORK, "one-mode")
    os.makedirs(one, exist_ok=True)
    with open(os.path.join(one, "trials.csv"), "w") as f:
        f.write("\n".join([lines[0]] + [l for l in lines[1:] if l.startswith("1,manual,")]) + "\n")
    run = subprocess.run([BIN, "analyse", one], capture_output=True, text=True)
    if run.returncode != 0 or "only one mode" not in run.stdout:
        fail(f"one mode: exit {run.returncode}, {run.stdout!r} {run.stderr!r}")
    with open(os.path.join(one, "analysis", "stats.json")) as f:
        got = json.load(f)["metrics"]["mse_bbox"]["all"]
    if got["friedman"] is not None or got["pairwise"] or list(got["median"]) != ["manual"]:
        fail(f"one mode: {got}")


bad_input()
check(STUDY)
check(hand_made("small", 8, 1))
check(hand_made("large", 60, 2))
if methods != {"exact", "permutation", "normal"}:
    fail(f"the checks met only SciPy's {sorted(methods)} Wilcoxon p-values")
print(f"check_stats: stats.json equals SciPy to 1e-9 in {checked['friedman']} Friedman tests, "
      f"{checked['wilcoxon']} Wilcoxon tests ({', '.join(sorted(methods))}) and "
      f"{checked['holm']} Holm-corrected p-values")
