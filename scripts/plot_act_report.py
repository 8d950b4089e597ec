#!/usr/bin/env python3
"""One SVG figure for the DAJI-Act report, standard library only (no matplotlib on CI machines).

  scripts/plot_act_report.py TRAIN_LOG.csv[,FINE_TUNE_LOG.csv…] TEACHER.json STUDENT.json OUT.svg

Several comma-separated logs are one run in stages: each continues the previous one's
iteration count, and a dashed line marks where a fine-tune starts.

Panels: (a) denoising MSE per iteration, (b) success % of the student-driven collection
rollouts per iteration, (c) per-behaviour velocity and arm tracking error, teacher vs
DAJI-Act, from `daji eval --behaviours all --json`.
"""
import csv
import json
import math
import sys

W, H = 1100, 380
PANEL_W, PANEL_H = 300, 250
TOP = 60


def esc(s):
    return str(s).replace("&", "&amp;").replace("<", "&lt;")


def axes(out, x0, title, xlabel, ylabel, xmax, ymin, ymax, log=False):
    out.append(f'<text x="{x0 + PANEL_W / 2}" y="{TOP - 20}" text-anchor="middle" font-size="14" font-weight="bold">{esc(title)}</text>')
    out.append(f'<rect x="{x0}" y="{TOP}" width="{PANEL_W}" height="{PANEL_H}" fill="none" stroke="#333"/>')
    out.append(f'<text x="{x0 + PANEL_W / 2}" y="{TOP + PANEL_H + 35}" text-anchor="middle" font-size="12">{esc(xlabel)}</text>')
    out.append(f'<text x="{x0 - 45}" y="{TOP + PANEL_H / 2}" text-anchor="middle" font-size="12" transform="rotate(-90 {x0 - 45} {TOP + PANEL_H / 2})">{esc(ylabel)}</text>')

    def ty(v):
        if log:
            v = math.log10(max(v, 1e-9))
            lo, hi = math.log10(ymin), math.log10(ymax)
        else:
            lo, hi = ymin, ymax
        return TOP + PANEL_H - (v - lo) / (hi - lo) * PANEL_H

    def tx(v):
        return x0 + v / xmax * PANEL_W

    ticks = []
    if log:
        e = math.floor(math.log10(ymin))
        while 10 ** e <= ymax * 1.0001:
            if 10 ** e >= ymin * 0.9999:
                ticks.append(10 ** e)
            e += 1
    else:
        step = (ymax - ymin) / 4
        ticks = [ymin + i * step for i in range(5)]
    for t in ticks:
        y = ty(t)
        out.append(f'<line x1="{x0}" x2="{x0 + PANEL_W}" y1="{y}" y2="{y}" stroke="#ddd"/>')
        out.append(f'<text x="{x0 - 5}" y="{y + 4}" text-anchor="end" font-size="10">{t:g}</text>')
    for i in range(5):
        v = xmax * i / 4
        out.append(f'<text x="{tx(v)}" y="{TOP + PANEL_H + 15}" text-anchor="middle" font-size="10">{v:g}</text>')
    return tx, ty


def line(out, pts, color):
    d = " ".join(f"{x:.1f},{y:.1f}" for x, y in pts)
    out.append(f'<polyline points="{d}" fill="none" stroke="{color}" stroke-width="2"/>')


def marks(out, tx, starts):
    for i in starts:
        out.append(f'<line x1="{tx(i):.1f}" x2="{tx(i):.1f}" y1="{TOP}" y2="{TOP + PANEL_H}" stroke="#888" stroke-dasharray="4,3"/>')
        out.append(f'<text x="{tx(i) - 3:.1f}" y="{TOP + PANEL_H - 6}" font-size="10" text-anchor="end">fine-tune</text>')


def main():
    log_paths, teacher_path, student_path, out_path = sys.argv[1:5]
    rows, it, starts = [], [], []
    for path in log_paths.split(","):
        stage = list(csv.DictReader(open(path)))
        offset = it[-1] if it else 0
        if it:
            starts.append(offset)
        rows += stage
        it += [offset + int(r["iteration"]) + 1 for r in stage]
    mse = [float(r["mse"]) for r in rows]
    succ = []
    for r in rows:
        e, f = int(r["episodes"]), int(r["falls"])
        succ.append(100.0 * (e - f) / e if e else 0.0)
    teacher = json.load(open(teacher_path))
    student = json.load(open(student_path))
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif">',
           f'<rect width="{W}" height="{H}" fill="white"/>']
    n = max(it)
    tx, ty = axes(out, 70, "(a) denoising MSE", "iteration", "MSE (sum over 29 joints)", n,
                  10 ** math.floor(math.log10(min(mse))), 10 ** math.ceil(math.log10(max(mse))), log=True)
    line(out, [(tx(i), ty(m)) for i, m in zip(it, mse)], "#1f77b4")
    marks(out, tx, starts)
    tx, ty = axes(out, 430, "(b) collection rollouts kept up", "iteration", "success % (20 s, pushes)", n, 0, 100)
    line(out, [(tx(i), ty(s)) for i, s in zip(it, succ)], "#2ca02c")
    marks(out, tx, starts)
    betas = [float(r["beta"]) for r in rows]
    for i, b in zip(it, betas):
        if b > 0:
            out.append(f'<rect x="{tx(i - 1)}" y="{TOP}" width="{tx(i) - tx(i - 1)}" height="{PANEL_H}" fill="#f0c080" opacity="0.3"/>')
    out.append(f'<text x="{tx(1) + 3}" y="{TOP + 14}" font-size="10">teacher-mixed warm start</text>')
    # (c) per-behaviour tracking errors.
    names = [s["scenario"] for s in teacher["summary"]]
    tsum = {s["scenario"]: s for s in teacher["summary"]}
    ssum = {s["scenario"]: s for s in student["summary"]}
    x0 = 790
    vmax = max([tsum[k].get("velocity_error") or 0 for k in names] + [ssum[k].get("velocity_error") or 0 for k in names if k in ssum] + [0.1])
    amax = max([tsum[k].get("arm_error_rad") or 0 for k in names] + [ssum[k].get("arm_error_rad") or 0 for k in names if k in ssum] + [0.05])
    ymax = max(vmax, amax) * 1.1
    out.append(f'<text x="{x0 + PANEL_W / 2}" y="{TOP - 20}" text-anchor="middle" font-size="14" font-weight="bold">(c) tracking error per behaviour</text>')
    out.append(f'<rect x="{x0}" y="{TOP}" width="{PANEL_W}" height="{PANEL_H}" fill="none" stroke="#333"/>')
    bw = PANEL_W / len(names)
    for j in range(5):
        v = ymax * j / 4
        y = TOP + PANEL_H - v / ymax * PANEL_H
        out.append(f'<line x1="{x0}" x2="{x0 + PANEL_W}" y1="{y}" y2="{y}" stroke="#ddd"/>')
        out.append(f'<text x="{x0 - 5}" y="{y + 4}" text-anchor="end" font-size="10">{v:.2f}</text>')
    for i, k in enumerate(names):
        for c, (src, key, color) in enumerate([(tsum, "velocity_error", "#999"), (ssum, "velocity_error", "#1f77b4"),
                                                (tsum, "arm_error_rad", "#e0a0a0"), (ssum, "arm_error_rad", "#d62728")]):
            v = (src.get(k) or {}).get(key) or 0.0
            h = v / ymax * PANEL_H
            x = x0 + i * bw + 1 + c * (bw - 2) / 4
            out.append(f'<rect x="{x:.1f}" y="{TOP + PANEL_H - h:.1f}" width="{(bw - 2) / 4:.1f}" height="{h:.1f}" fill="{color}"/>')
        out.append(f'<text x="{x0 + i * bw + bw / 2}" y="{TOP + PANEL_H + 8}" font-size="8" text-anchor="end" transform="rotate(-60 {x0 + i * bw + bw / 2} {TOP + PANEL_H + 8})">{esc(k)}</text>')
    legend = [("#999", "teacher vel. err"), ("#1f77b4", "DAJI-Act vel. err"), ("#e0a0a0", "teacher arm err (rad)"), ("#d62728", "DAJI-Act arm err (rad)")]
    for i, (c, t) in enumerate(legend):
        out.append(f'<rect x="{x0 + 5}" y="{TOP + 5 + i * 13}" width="9" height="9" fill="{c}"/>')
        out.append(f'<text x="{x0 + 18}" y="{TOP + 13 + i * 13}" font-size="10">{esc(t)}</text>')
    out.append("</svg>")
    open(out_path, "w").write("\n".join(out))
    print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
