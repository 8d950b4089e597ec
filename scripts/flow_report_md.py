#!/usr/bin/env python3
"""Markdown tables of the DAJI-Flow report from `scripts/flow_report.sh`'s JSON files.

  scripts/flow_report_md.py MODEL_DIR

Accuracy comes from `daji eval` (against each behaviour's nominal command). A second column
re-scores the same rollouts against the velocity the teacher actually reaches for the
behaviour (the demonstrations DAJI learned from; the holosoma walker sidesteps at about half
its 0.3 m/s command), with the same tolerances.
"""
import json
import sys
from pathlib import Path

TOL, ZERO, HAND = 0.3, 0.15, 0.7


def load(p):
    return json.load(open(p)) if Path(p).exists() else None


def teacher_velocity(teacher):
    return {s["scenario"]: s["achieved"] for s in teacher["summary"]}


def accurate_vs(r, nominal):
    if r["fell"] or r["achieved"] is None:
        return False
    cmd, a = r["commanded"], r["achieved"]
    gesture = r["hand_correlation"] is not None
    walking = (not gesture) or any(abs(c) > 1e-9 for c in cmd)
    ok_v = True
    for i in range(3):
        if abs(cmd[i]) < 1e-9:
            ok_v &= abs(a[i]) <= ZERO
        else:
            n = nominal[i]
            ok_v &= (a[i] > 0) == (n > 0) and abs(a[i] - n) <= TOL * abs(n)
    ok_g = (not gesture) or r["hand_correlation"] >= HAND
    return (ok_v or not walking) and ok_g


def guidance(doc):
    """The guidance weight in the controller's name ("… (guidance W) + DAJI-Act …")."""
    c = doc["controller"]
    return c.split("(guidance ", 1)[1].split(")", 1)[0] if "(guidance " in c else "1"


def pct(xs):
    return 100.0 * sum(xs) / len(xs) if xs else float("nan")


def follow_row(label, doc, tv):
    a = doc["all"]
    rel = pct([accurate_vs(r, tv[r["scenario"]]) for r in doc["rollouts"]])
    hand = [r["hand_correlation"] for r in doc["rollouts"] if r["hand_correlation"] is not None]
    return (f"| {label} | {a['rollouts']} | {a['success_pct']:.1f} | {a['accuracy_pct']:.1f} | {rel:.1f} | "
            f"{a['velocity_error']:.3f} | {sum(hand) / len(hand):.2f} | {a['peak_jerk']:.3f} / {a['mean_jerk']:.4f} |")


def stream_row(label, doc):
    a = doc["all"]
    return (f"| {label} | {a['rollouts']} | {a['success_pct']:.1f} | {a['switch_peak_jerk']:.3f} / {a['switch_mean_jerk']:.4f} | "
            f"{a['peak_jerk']:.3f} / {a['mean_jerk']:.4f} | {a['velocity_error']:.3f} | {a['arm_error_rad']:.3f} |")


SETS = (("validation", "held out of training; the model is chosen on it"),
        ("validation_requests", "a second validation set of requests, held out of training"),
        ("test_requests", "requests written before this model's run; reported once"),
        ("test_everyday", "everyday wording, never trained on; reported once for this model"))
FOLLOW_HEAD = ("| row | rollouts | success % | accuracy % (nominal) | accuracy % (teacher's velocity) | "
               "velocity error | hand r (gestures) | PJ / MJ |\n|---|---|---|---|---|---|---|---|")


def per_behaviour(rows, tv):
    """Success / accuracy (nominal) / accuracy (teacher's velocity) per behaviour, one column a row."""
    print("| behaviour | " + " | ".join(n for n, _ in rows) + " |")
    print("|---|" + "---|" * len(rows))
    for s in rows[0][1]["summary"]:
        k = s["scenario"]
        cells = []
        for _, d in rows:
            su = {x["scenario"]: x for x in d["summary"]}[k]
            rel = pct([accurate_vs(r, tv[k]) for r in d["rollouts"] if r["scenario"] == k])
            cells.append(f"{su['success_pct']:.0f} / {su['accuracy_pct']:.0f} / {rel:.0f}")
        print(f"| {k} | " + " | ".join(cells) + " |")
    print()


def main():
    rep = Path(sys.argv[1]) / "report"
    tf, ts = load(rep / "teacher_follow.json"), load(rep / "teacher_stream.json")
    tv = teacher_velocity(tf)
    follows = [(name, role, load(rep / f"follow_{name}.json")) for name, role in SETS]
    follows = [(n, r, d) for n, r, d in follows if d]
    print("### Instruction following\n")
    print(f"{tf['all']['rollouts']} lockstep rollouts of 20 s per row: every behaviour × 5 seeds, ±0.05 rad initial "
          "joint noise, no pushes. DAJI is instructed with each behaviour's phrasings of one set (data/phrases/, "
          "two per behaviour in validation, four in validation_requests and test_requests, five in test_everyday, in turn); the teacher row is the composite teacher on the scripted reference itself "
          "(no language), the upper bound. \"Teacher's velocity\": each walking behaviour judged against the velocity "
          "the teacher achieves instead of the nominal one.\n")
    print(FOLLOW_HEAD)
    print(follow_row("teacher (scripted reference)", tf, tv))
    for name, role, d in follows:
        print(follow_row(f"DAJI, {name} phrasings ({role}), guidance w = {guidance(d)}", d, tv))
    print()
    print("Per behaviour, success % / accuracy % (nominal) / accuracy % (teacher's velocity):\n")
    per_behaviour([("teacher", tf)] + [(f"DAJI, {n}", d) for n, _, d in follows], tv)
    fs = load(rep / "stream.json")
    if fs:
        print("### Streaming: a new instruction every 5 s\n")
        print(f"{fs['all']['rollouts']} lockstep rollouts of 60 s, a random behaviour every 5 s (development "
              "phrasings for DAJI, hard switches of the scripted reference for the teacher).\n")
        print("| row | rollouts | success % | switch PJ / MJ | PJ / MJ | velocity error | arm error (rad) |")
        print("|---|---|---|---|---|---|---|")
        print(stream_row("teacher (hard switches)", ts))
        print(stream_row(f"DAJI, guidance w = {guidance(fs)}", fs))
        print()
    sf, ss = (load(rep / f"self_conditioning_{k}.json") for k in ("follow", "stream"))
    mf = load(rep / "follow_validation.json")
    if sf and mf:
        print("### Ablation: self-conditioning (the paper's Table 5)\n")
        print("The same run of scripts/train_flow.sh with scheduled self-conditioning (`--ablation`). Validation "
              "phrasings (70 rollouts of 20 s) and streaming (10 rollouts of 60 s), as above.\n")
        print("| row | success % | accuracy % (nominal) | accuracy % (teacher's velocity) | velocity error | hand r | "
              "streaming success % | switch PJ / MJ |")
        print("|---|---|---|---|---|---|---|---|")
        for label, f, st in [("shipped, without self-conditioning", mf, fs),
                             ("with scheduled self-conditioning", sf, ss)]:
            a = f["all"]
            rel = pct([accurate_vs(r, tv[r["scenario"]]) for r in f["rollouts"]])
            hand = [r["hand_correlation"] for r in f["rollouts"] if r["hand_correlation"] is not None]
            sa = st["all"] if st else None
            stream = (f"{sa['success_pct']:.1f} | {sa['switch_peak_jerk']:.3f} / {sa['switch_mean_jerk']:.4f}"
                      if sa else "— | —")
            print(f"| {label} | {a['success_pct']:.1f} | {a['accuracy_pct']:.1f} | {rel:.1f} | {a['velocity_error']:.3f} | "
                  f"{sum(hand) / len(hand):.2f} | {stream} |")

if __name__ == "__main__":
    main()
