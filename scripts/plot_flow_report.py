#!/usr/bin/env python3
"""One SVG figure for the DAJI-Flow report, standard library only.

  scripts/plot_flow_report.py MODEL_DIR OUT.svg

Panels: (a) training flow-matching loss, (b) held-out-phrasing sampled-chunk MSE, both for the
run of scripts/train_flow.sh and, when trained, its self-conditioning ablation, (c) per-behaviour
accuracy of the teacher and of DAJI on each phrasing set.
"""
import csv
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from plot_act_report import PANEL_H, PANEL_W, TOP, axes, esc, line  # noqa: E402

W, H = 1100, 470


def curve(path, key):
    path = Path(path)
    if not path.exists():
        return []
    return [(int(r["step"]), float(r[key])) for r in csv.DictReader(open(path)) if r[key] not in ("", "NaN")]


def main():
    model, out_path = Path(sys.argv[1]), sys.argv[2]
    rep = model / "report"
    runs = [(model / "train_log.csv", "#1f77b4", "scripts/train_flow.sh (no self-cond.)"),
            (rep / "self_conditioning_train_log.csv", "#ff7f0e", "with scheduled self-cond.")]
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif">',
           f'<rect width="{W}" height="{H}" fill="white"/>']
    for x0, key, title, ylabel in [(70, "loss", "(a) training loss", "flow-matching loss"),
                                   (430, "val_sample_mse", "(b) held-out phrasings", "sampled-chunk MSE")]:
        cs = [(curve(p, key), c, n) for p, c, n in runs]
        vals = [v for c, _, _ in cs for _, v in c]
        steps = [s for c, _, _ in cs for s, _ in c]
        if not vals:
            continue
        tx, ty = axes(out, x0, title, "step", ylabel, max(steps), 10 ** math.floor(math.log10(min(vals))),
                      10 ** math.ceil(math.log10(max(vals))), log=True)
        for i, (c, color, name) in enumerate(cs):
            if c:
                line(out, [(tx(s), ty(v)) for s, v in c], color)
                out.append(f'<text x="{x0 + PANEL_W - 5}" y="{TOP + 14 + 13 * i}" text-anchor="end" font-size="10" fill="{color}">{esc(name)}</text>')
    series = [("teacher_follow.json", "#999", "teacher (scripted)"),
              ("follow_validation.json", "#2ca02c", "DAJI, validation phrasings"),
              ("follow_test_requests.json", "#d62728", "DAJI, test requests"),
              ("follow_test_everyday.json", "#9467bd", "DAJI, everyday test wording")]
    docs = [(json.load(open(rep / f)), c, n) for f, c, n in series if (rep / f).exists()]
    if docs:
        x0 = 790
        names = [s["scenario"] for s in docs[0][0]["summary"]]
        out.append(f'<text x="{x0 + PANEL_W / 2}" y="{TOP - 20}" text-anchor="middle" font-size="14" font-weight="bold">(c) accuracy per behaviour (%)</text>')
        out.append(f'<rect x="{x0}" y="{TOP}" width="{PANEL_W}" height="{PANEL_H}" fill="none" stroke="#333"/>')
        for j in range(5):
            y = TOP + PANEL_H - j / 4 * PANEL_H
            out.append(f'<line x1="{x0}" x2="{x0 + PANEL_W}" y1="{y}" y2="{y}" stroke="#ddd"/>')
            out.append(f'<text x="{x0 - 5}" y="{y + 4}" text-anchor="end" font-size="10">{25 * j}</text>')
        bw = PANEL_W / len(names)
        for i, k in enumerate(names):
            for c, (doc, color, _) in enumerate(docs):
                s = {x["scenario"]: x for x in doc["summary"]}.get(k) or {}
                v = s.get("accuracy_pct") or 0.0
                h = v / 100 * PANEL_H
                x = x0 + i * bw + 1 + c * (bw - 2) / len(docs)
                out.append(f'<rect x="{x:.1f}" y="{TOP + PANEL_H - h:.1f}" width="{(bw - 2) / len(docs):.1f}" height="{h:.1f}" fill="{color}"/>')
            out.append(f'<text x="{x0 + i * bw + bw / 2}" y="{TOP + PANEL_H + 8}" font-size="8" text-anchor="end" transform="rotate(-60 {x0 + i * bw + bw / 2} {TOP + PANEL_H + 8})">{esc(k)}</text>')
        for i, (_, c, n) in enumerate(docs):
            out.append(f'<rect x="{x0 + 5}" y="{TOP + PANEL_H + 75 + i * 13}" width="9" height="9" fill="{c}"/>')
            out.append(f'<text x="{x0 + 18}" y="{TOP + PANEL_H + 83 + i * 13}" font-size="10">{esc(n)}</text>')
    out.append("</svg>")
    open(out_path, "w").write("\n".join(out))
    print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
