#!/usr/bin/env python3
"""One SVG figure for the DAJI-Flow report, standard library only.

  scripts/plot_flow_report.py MODEL_DIR OUT.svg

Panels: (a) training flow-matching loss, (b) held-out-phrasing sampled-chunk MSE, both for
the self-conditioned run (stage 1, then stage 2 from its weights) and the ablation, (c)
per-behaviour accuracy of the teacher, DAJI (Flow + Act, guided and unguided) and the
ablation on held-out phrasings.
"""
import csv
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from plot_act_report import PANEL_H, PANEL_W, TOP, axes, esc, line  # noqa: E402

W, H = 1100, 470


def rows(path):
    """A training log, preceded by its earlier stages' (train_log_stage1.csv to 9
    beside it), whose steps come first: each stage starts from the
    previous one's weights."""
    path = Path(path)
    if not path.exists():
        return []
    out, offset = [], 0
    for f in [path.with_name(path.stem + f"_stage{k}.csv") for k in range(1, 10)] + [path]:
        if not f.exists():
            continue
        for r in csv.DictReader(open(f)):
            out.append(dict(r, step=str(int(r["step"]) + offset)))
        offset = int(out[-1]["step"]) if out else 0
    return out


def curve(path, key):
    return [(int(r["step"]), float(r[key])) for r in rows(path) if r[key] not in ("", "NaN")]


def main():
    model, out_path = Path(sys.argv[1]), sys.argv[2]
    rep = model / "report"
    runs = [(model / "train_log.csv", "#1f77b4", "stages 1 + 2 (padded text) + 3–10 (text)"),
            (rep / "nosc_train_log.csv", "#ff7f0e", "w/o self-cond."),
            (rep / "nosc_stage1_train_log.csv", "#ff7f0e", "w/o self-cond. (stage 1)")]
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
              ("flow_follow.json", "#1f77b4", "DAJI stage 9 + Act stage 5 (shipped)"),
              ("stage7_follow.json", "#aec7e8", "stage 7 + Act stage 5"),
              ("act4_flow_follow.json", "#bcbd22", "stage 7 + Act stage 4"),
              ("stage5_act2_follow.json", "#d62728", "stage 5, stage-2 Act"),
              ("stage4_follow.json", "#17becf", "stage 4, guided"),
              ("stage3_follow.json", "#8c564b", "stage 3, guided"),
              ("stage2_follow.json", "#9467bd", "stage 2 (padded text), guided"),
              ("stage7_w1_follow.json", "#2ca02c", "stage 7 unguided (w = 1)"),
              ("nosc_follow.json", "#ff7f0e", "w/o self-cond."),
              ("nosc_stage1_follow.json", "#ff7f0e", "w/o self-cond. (stage 1)")]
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
