"""The time gaps the safety check accepted, against those in scenarios that ended in an
ego near miss or collision: a histogram per column, as SVG.

    python3 scripts/safety_gaps.py out/safety/stress docs/figures/safety-gaps-stress.svg

Reads the run's steps.csv (safety_gap_s: the smallest gap of any road user the check
tested, for each GO it let through) and results.json (each scenario's ego near misses and
collisions). No plotting library: the SVG is written by hand. It also prints, per column,
the gaps accepted in scenarios that ended in an ego collision (near misses left out).
"""
import csv
import json
import sys

BINS = [(-1.0 + 0.5 * i, -0.5 + 0.5 * i) for i in range(22)]  # [-1, 10) s
COLUMNS = ["fsm", "qmdp", "pomcp", "despot", "oracle"]


def load(run):
    results = json.load(open(f"{run}/results.json"))
    incident, collided = {}, set()
    for s in results["per_scenario"]:
        for name, p in s["planners"].items():
            key = (name, str(s["scenario"]))
            incident[key] = p["ego_near_misses"] + p["ego_collisions"] > 0
            if p["ego_collisions"] > 0:
                collided.add(key)
    gaps = {c: ([], []) for c in COLUMNS}
    in_collisions = {c: [] for c in COLUMNS}
    for r in csv.DictReader(open(f"{run}/steps.csv")):
        if not r["safety_gap_s"] or r["planner"] not in gaps:
            continue
        g = float(r["safety_gap_s"])
        key = (r["planner"], r["scenario"])
        gaps[r["planner"]][incident[key]].append(g)
        if key in collided:
            in_collisions[r["planner"]].append(g)
    return gaps, in_collisions, collided


def histogram(values):
    counts = [0] * len(BINS)
    for v in values:
        for i, (lo, hi) in enumerate(BINS):
            if lo <= v < hi or (i == len(BINS) - 1 and v >= lo):
                counts[i] += 1
                break
    return counts


def svg(gaps, title):
    w, h, pad, row = 760, 150, 50, 170
    cols = [c for c in COLUMNS if gaps[c][0] or gaps[c][1]]
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{pad + row * len(cols) + 30}" font-family="sans-serif" font-size="11">',
        f'<text x="{w / 2}" y="20" text-anchor="middle" font-size="14">{title}</text>',
        f'<text x="{w / 2}" y="36" text-anchor="middle">grey: GOs let through in scenarios without an ego incident; red: in scenarios with an ego near miss or collision (share of each)</text>',
    ]
    for k, c in enumerate(cols):
        top = pad + k * row
        quiet, incident = gaps[c]
        hq, hi = histogram(quiet), histogram(incident)
        nq, ni = max(len(quiet), 1), max(len(incident), 1)
        peak = max([x / nq for x in hq] + [x / ni for x in hi] + [1e-9])
        bw = (w - 2 * pad) / len(BINS)
        out.append(f'<text x="{pad}" y="{top + 12}">{c}: {len(quiet)} GOs without incident, {len(incident)} with</text>')
        base = top + h
        out.append(f'<line x1="{pad}" y1="{base}" x2="{w - pad}" y2="{base}" stroke="black"/>')
        for i, (lo, _) in enumerate(BINS):
            x = pad + i * bw
            for share, colour, off in ((hq[i] / nq, "#999", 0), (hi[i] / ni, "#d33", bw / 2)):
                bh = (h - 25) * share / peak
                out.append(f'<rect x="{x + off:.1f}" y="{base - bh:.1f}" width="{bw / 2 - 1:.1f}" height="{bh:.1f}" fill="{colour}"/>')
            if i % 2 == 0:
                out.append(f'<text x="{x:.1f}" y="{base + 12}" text-anchor="middle">{lo:g}</text>')
        out.append(f'<text x="{w - pad}" y="{base + 24}" text-anchor="end">smallest accepted time gap, s (the exit margin is 1 s)</text>')
    out.append("</svg>")
    return "\n".join(out)


if __name__ == "__main__":
    run, target = sys.argv[1], sys.argv[2]
    g, in_collisions, collided = load(run)
    open(target, "w").write(svg(g, f"Time gaps the safety check accepted: {run}"))
    for c in COLUMNS:
        quiet, incident = g[c]
        if quiet or incident:
            below = lambda xs: sum(1 for x in xs if x < 2.0) / max(len(xs), 1)
            hit = sorted(in_collisions[c])
            scenarios = sum(1 for (name, _) in collided if name == c)
            print(f"{c}: {len(quiet)} accepted GOs without incident ({100 * below(quiet):.0f} % under 2 s), "
                  f"{len(incident)} with ({100 * below(incident):.0f} % under 2 s); "
                  f"{len(hit)} in its {scenarios} collision scenarios"
                  + (f" ({hit[0]:.2f}-{hit[-1]:.2f} s, {sum(1 for x in hit if x < 2.0)} under 2 s)" if hit else ""))
