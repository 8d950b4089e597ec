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


def guidance_rows(rep, prefix, name, tv):
    """The rows of PREFIX_w1_follow.json (unguided) and PREFIX_w3_follow.json, where present."""
    for w in ("1", "3"):
        d = load(rep / f"{prefix}_w{w}_follow.json")
        if d:
            label = "unguided (w = 1, the paper's sampling)" if w == "1" else f"guidance w = {w}"
            print(follow_row(f"{name}, {label}", d, tv))


def phrasing_set(rep, tv, key, title, text, rows):
    """The table of one more phrasing set (`daji eval --phrasings KEY`): ROWS of (label, file)
    that exist, each labelled with its guidance."""
    docs = [(n, load(rep / f)) for n, f in rows]
    docs = [(n, d) for n, d in docs if d]
    if not docs:
        return
    print(f"### {title}\n")
    print(text + "\n")
    print("| row | rollouts | success % | accuracy % (nominal) | accuracy % (teacher's velocity) | velocity error | hand r (gestures) | PJ / MJ |")
    print("|---|---|---|---|---|---|---|---|")
    for n, d in docs:
        label = n if "guidance w" in n else f"{n}, guidance w = {guidance(d)}"
        print(follow_row(label, d, tv))
    print()


def main():
    rep = Path(sys.argv[1]) / "report"
    tf, ff, nf = (load(rep / f"{k}_follow.json") for k in ("teacher", "flow", "nosc"))
    ts, fs, ns = (load(rep / f"{k}_stream.json") for k in ("teacher", "flow", "nosc"))
    tv = teacher_velocity(tf)
    print("### Instruction following (held-out phrasings)\n")
    print(f"{ff['all']['rollouts']} lockstep rollouts of 20 s per row: every behaviour × 5 seeds, ±0.05 rad initial "
          "joint noise, no pushes. DAJI is instructed with the behaviour's held-out phrasings (never seen in training, "
          "alternating between its two); the teacher row is the composite teacher on the scripted reference itself "
          "(no language), the upper bound. \"Teacher's velocity\": each walking behaviour judged against the velocity the "
          "teacher of the first row achieves instead of the nominal one (so rows measured against the PPO-only teacher "
          "read differently in earlier reports).\n")
    print("| row | rollouts | success % | accuracy % (nominal) | accuracy % (teacher's velocity) | velocity error | hand r (gestures) | PJ / MJ |")
    print("|---|---|---|---|---|---|---|---|")
    print(follow_row("teacher (scripted reference)", tf, tv))
    print(follow_row(f"DAJI: Flow + Act (ours), guidance w = {guidance(ff)}", ff, tv))
    guidance_rows(rep, "flow", "DAJI", tv)
    if nf:
        print(follow_row("DAJI w/o self-conditioning", nf, tv))
    # Stage 9 (the default until session 19), stage 8 (the first on 23 phrasings) and stage 7
    # (the default until session 18), with DAJI-Act stage 5; stage 7 also unguided and at w = 3.
    for f, label in (("s22_follow.json", "stage 10's recipe with seed 22 (not shipped)"),
                     ("stage9_follow.json", "stage 9 (the default until session 19)"),
                     ("stage8_follow.json", "stage 8 (23 phrasings, 600 steps from stage 7)"),
                     ("stage7_follow.json", "stage 7 (the default until session 18)")):
        d = load(rep / f)
        if d:
            print(follow_row(f"{label}, guidance w = {guidance(d)}", d, tv))
    guidance_rows(rep, "stage7", "stage 7", tv)
    # Earlier measurements: stage 6 (the default until session 16) with the Act safety band,
    # with token dropout 0.5 and at w = 3; with the clamp at the URDF limits (before session
    # 15); stage 5 with DAJI-Act stages 4 and 2 (the default until session 14).
    t4 = load(rep / "act4_teacher_follow.json")
    if t4:
        print(follow_row("teacher with the PPO walker only (DAJI-Act stage 4's)", t4, tv))
    for f, label in (("act4_flow_follow.json", "stage 7 + Act stage 4 (the default until session 17)"),
                     ("stage6_band_follow.json", "stage 6 + Act stage 4 (the default until session 16)"),
                     ("tok5_follow.json", "stage 6 + token dropout 0.5 (not shipped)"),
                     ("stage6_band_w3_follow.json", "stage 6 at w = 3 (not shipped)"),
                     ("stage6_follow.json", "stage 6, Act targets clamped at the URDF limits"),
                     ("stage5_act4_follow.json", "stage 5 + Act stage 4"),
                     ("stage5_act2_follow.json", "stage 5 + Act stage 2 (the default until session 14)")):
        d = load(rep / f)
        if d:
            print(follow_row(f"{label}, guidance w = {guidance(d)}", d, tv))
    # Stages 4 and 3 (real text), stage 2 (padded text features), all with Act stage 2.
    s4f = load(rep / "stage4_follow.json")
    if s4f:
        print(follow_row(f"stage 4 (Act stage 2), guidance w = {guidance(s4f)}", s4f, tv))
    s3f = load(rep / "stage3_follow.json")
    if s3f:
        print(follow_row(f"stage 3 (Act stage 2), guidance w = {guidance(s3f)}", s3f, tv))
    s2f, s2w1 = load(rep / "stage2_follow.json"), load(rep / "stage2_w1_follow.json")
    if s2f:
        print(follow_row(f"stage 2 (padded text), guidance w = {guidance(s2f)}", s2f, tv))
    if s2w1:
        print(follow_row("stage 2 (padded text), unguided (w = 1)", s2w1, tv))
    for f in sorted(rep.glob("stage2_sweep_w*_follow.json")):
        d = load(f)
        print(follow_row(f"stage 2 sweep: guidance w = {guidance(d)}", d, tv))
    print()
    print("Per behaviour, success % / accuracy % (nominal) / accuracy % (teacher's velocity):\n")
    extra = [(n, load(rep / f)) for n, f in (("stage 9", "stage9_follow.json"),
                                              ("stage 8", "stage8_follow.json"),
                                              ("stage 7", "stage7_follow.json"),
                                              ("stage 7, w = 3", "stage7_w3_follow.json"),
                                              ("stage 6", "stage6_band_follow.json"),
                                              ("token dropout 0.5", "tok5_follow.json"),
                                              ("w/o self-cond.", "nosc_follow.json"),
                                              ("stage 5 + Act 2", "stage5_act2_follow.json"),
                                              ("stage 4", "stage4_follow.json"),
                                              ("stage 3", "stage3_follow.json"),
                                              ("stage 2 (padded text)", "stage2_follow.json"))]
    extra = [(n, d) for n, d in extra if d]
    heads = ["teacher", "DAJI"] + [n for n, _ in extra]
    print("| behaviour | " + " | ".join(heads) + " |")
    print("|---|" + "---|" * len(heads))
    docs = [tf, ff] + [d for _, d in extra]
    for s in tf["summary"]:
        k = s["scenario"]
        cells = []
        for d in docs:
            su = {x["scenario"]: x for x in d["summary"]}[k]
            rel = pct([accurate_vs(r, tv[k]) for r in d["rollouts"] if r["scenario"] == k])
            cells.append(f"{su['success_pct']:.0f} / {su['accuracy_pct']:.0f} / {rel:.0f}")
        print(f"| {k} | " + " | ".join(cells) + " |")
    print()
    phrasing_set(rep, tv, "fresh", "Instruction following, fresh held-out phrasings",
                 "The same 70 rollouts with a second held-out set (`daji eval --phrasings fresh`, `FRESH_PHRASES`): 28 "
                 "phrasings written in session 18 before any model was measured on them and used to choose nothing, "
                 "whereas the first held-out set had steered the choices of sessions 14–18 (session 19 looked at the "
                 "open-loop probe of stage 9 on them before designing the off-span text noise). The teacher row above "
                 "holds (it reads no text).",
                 (("DAJI: Flow + Act (ours)", "fresh_follow.json"),
                  ("stage 10's recipe with seed 22 (not shipped)", "s22_fresh_follow.json"),
                  ("stage 9 (the default until session 19)", "stage9_fresh_follow.json"),
                  ("stage 7 (the default until session 18)", "stage7_fresh_follow.json")))
    phrasing_set(rep, tv, "val", "Instruction following, validation phrasings",
                 "The same 70 rollouts with the validation set (`daji eval --phrasings val`, `VAL_PHRASES`): 28 "
                 "phrasings written in session 19 before any model ran on them, the set that session 19's choices "
                 "(text noise, guidance) were made on.",
                 (("DAJI: Flow + Act (ours)", "val_follow.json"),
                  ("stage 9 (the default until session 19)", "stage9_val_follow.json"),
                  ("stage 9, guidance w = 3", "stage9_val_w3_follow.json"),
                  ("stage 9, guidance w = 4", "stage9_val_w4_follow.json"),
                  ("stage 9 + 600 steps with isotropic text noise 0.5 (not shipped)", "noise5_val_follow.json")))
    print("### Streaming: a new instruction every 5 s\n")
    print(f"{fs['all']['rollouts']} lockstep rollouts of 60 s per row (12 segments each, random behaviours, never the same "
          "twice in a row; the same sequences for every row). Each segment is generated for its duration from the history "
          "of what was executed, then the next instruction follows (held-out phrasings). The teacher switches its command "
          "and arm script hard at the same times. Switch PJ / MJ: jerk within ±0.5 s of the switches (rad/tick³).\n")
    print("| row | rollouts | success % | switch PJ / MJ | PJ / MJ | velocity error | arm error (rad) |")
    print("|---|---|---|---|---|---|---|")
    print(stream_row("teacher, hard switches", ts))
    print(stream_row(f"DAJI: Flow + Act (ours), guidance w = {guidance(fs)}", fs))
    if ns:
        print(stream_row("DAJI w/o self-conditioning", ns))
    t4s = load(rep / "act4_teacher_stream.json")
    if t4s:
        print(stream_row("teacher with the PPO walker only, hard switches", t4s))
    for f, label in (("stage8_stream.json", "stage 8 + Act stage 5"),
                     ("stage7_stream.json", "stage 7 + Act stage 5 (the default until session 18)"),
                     ("act4_flow_stream.json", "stage 7 + Act stage 4 (the default until session 17)"),
                     ("stage6_band_stream.json", "stage 6 + Act stage 4 (the default until session 16)"),
                     ("stage6_stream.json", "stage 6, Act targets clamped at the URDF limits"),
                     ("stage5_act2_stream.json", "stage 5 + Act stage 2 (the default until session 14)")):
        d = load(rep / f)
        if d:
            print(stream_row(f"{label}, guidance w = {guidance(d)}", d))
    s4s = load(rep / "stage4_stream.json")
    if s4s:
        print(stream_row(f"stage 4 (Act stage 2), guidance w = {guidance(s4s)}", s4s))
    s3s = load(rep / "stage3_stream.json")
    if s3s:
        print(stream_row(f"stage 3 (Act stage 2), guidance w = {guidance(s3s)}", s3s))
    s2s = load(rep / "stage2_stream.json")
    if s2s:
        print(stream_row(f"stage 2 (padded text), guidance w = {guidance(s2s)}", s2s))
    s1f, s1s = load(rep / "stage1_follow.json"), load(rep / "stage1_stream.json")
    a1f, a1s = load(rep / "nosc_stage1_follow.json"), load(rep / "nosc_stage1_stream.json")
    if s1f and a1f:
        print()
        print("### Ablation: self-conditioning (the paper's Table 5), at stage 1\n")
        print("Stage 1 is the paper's recipe alone (2000 steps, no text dropout, unguided sampling). The ablation branches "
              "from its step-1000 snapshot and finishes the same schedule teacher-forced only. Instruction following on "
              "held-out phrasings (70 rollouts of 20 s) and streaming (10 rollouts of 60 s), as above.\n")
        print("| row | success % | accuracy % (nominal) | accuracy % (teacher's velocity) | velocity error | hand r | streaming success % | switch PJ / MJ |")
        print("|---|---|---|---|---|---|---|---|")
        for label, f, st in [("stage 1, scheduled self-conditioning", s1f, s1s),
                             ("stage 1 w/o self-conditioning", a1f, a1s)]:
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
