#!/usr/bin/env python3
"""Markdown tables of the DAJI-Act report from `scripts/act_report.sh`'s JSON files.

  scripts/act_report_md.py REPORT_DIR [ABLATION_DIR]
"""
import json
import sys
from pathlib import Path


def load(d, name):
    p = Path(d) / name
    return json.load(open(p)) if p.exists() else None


def row(label, doc):
    a = doc["all"]
    return (f"| {label} | {a['success_pct']:.1f} | {a['fall_pct']:.1f} | {a['velocity_error']:.3f} | "
            f"{a['arm_error_rad']:.3f} | {a['peak_jerk']:.3f} / {a['mean_jerk']:.4f} | "
            f"{a['latency_p50_us']:.0f} / {a['latency_p99_us']:.0f} |")


def main():
    d = sys.argv[1]
    t20, s20 = load(d, "teacher_20s.json"), load(d, "student_20s.json")
    t60, s60 = load(d, "teacher_60s.json"), load(d, "student_60s.json")
    n = t20["all"]["rollouts"]
    seeds = n // len(t20["summary"])
    print(f"Table 1 (re-measured): {n} lockstep rollouts of 20 s per row, every behaviour × {seeds} seeds, "
          "±0.05 rad initial joint noise, pushes up to 0.4 m/s every 4 s, the same seeds for every row.\n")
    print("| row | success % | fall % | velocity error | arm error (rad) | PJ / MJ (rad/tick³) | latency p50 / p99 (µs) |")
    print("|---|---|---|---|---|---|---|")
    print(row("teacher (walker + scripted arms)", t20))
    print(row("DAJI-Act 64D (ours)", s20))
    if len(sys.argv) > 2:
        ab = load(sys.argv[2], "student_20s.json")
        if ab:
            print(row("DAJI-Act 16D (ablation)", ab))
    ts, ss = t20["all"], s20["all"]
    print()
    print(f"- success ratio DAJI-Act / teacher: {ss['success_pct'] / ts['success_pct'] * 100:.1f} % (goal ≥ 95 %)")
    print(f"- velocity tracking error ratio: {ss['velocity_error'] / ts['velocity_error']:.2f}× (goal ≤ 1.3×)")
    print(f"- arm tracking error ratio: {ss['arm_error_rad'] / ts['arm_error_rad']:.2f}× (goal ≤ 1.3×)")
    print(f"- behaviour accuracy (the DAJI-Flow criteria): teacher {ts['accuracy_pct']:.1f} %, DAJI-Act {ss['accuracy_pct']:.1f} %")
    print()
    n60 = t60["all"]["rollouts"] // len(t60["summary"]) if t60 else 0
    print(f"Per behaviour (20 s: {seeds} seeds; Succ.@60s: {n60} rollouts of 60 s with pushes, the share that stayed up):\n")
    print("| behaviour | succ % teacher / ours | accuracy % teacher / ours | velocity error teacher / ours | arm error (rad) teacher / ours | Succ.@60s % teacher / ours |")
    print("|---|---|---|---|---|---|")
    tb = {s["scenario"]: s for s in t20["summary"]}
    sb = {s["scenario"]: s for s in s20["summary"]}
    t6 = {s["scenario"]: s for s in t60["summary"]} if t60 else {}
    s6 = {s["scenario"]: s for s in s60["summary"]} if s60 else {}
    for k in tb:
        a, b = tb[k], sb[k]
        l6 = (f"{t6[k]['success_pct']:.0f} / {s6[k]['success_pct']:.0f}"
              if k in t6 and k in s6 else "—")
        print(f"| {k} | {a['success_pct']:.0f} / {b['success_pct']:.0f} | {a['accuracy_pct']:.0f} / {b['accuracy_pct']:.0f} | "
              f"{a['velocity_error']:.3f} / {b['velocity_error']:.3f} | "
              f"{a['arm_error_rad']:.3f} / {b['arm_error_rad']:.3f} | {l6} |")
    if t60 and s60:
        print()
        print(f"Succ.@60s over all behaviours: teacher {t60['all']['success_pct']:.1f} %, DAJI-Act {s60['all']['success_pct']:.1f} %.")


if __name__ == "__main__":
    main()
