#!/usr/bin/env python3
"""Side-by-side tables of several `rowguard suite` outputs (docs/RESULTS.md).

    scripts/suite_table.py [--metrics A,B] [--uncleared] LABEL=DIR [LABEL=DIR ...]

Prints, for every metric of the whole-suite table in each DIR/table.md, one row per
planner with a column per LABEL. `--uncleared` prints instead, per LABEL, how many
scenarios each planner did not clear within the episode (DIR/results.json).
"""
import argparse
import json
import pathlib

PLANNERS = ["FSM", "QMDP", "POMCP", "DESPOT", "Oracle"]
EPISODE_S = 40.0


def whole_suite_rows(folder):
    """{metric: [cell per planner]} from the first table of `folder`/table.md."""
    text = (pathlib.Path(folder) / "table.md").read_text().split("## Adversarial")[0]
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("|")[1:-1]]
        if len(cells) == 1 + len(PLANNERS) and cells[0][:1] in "↑↓":
            rows[cells[0][2:]] = [c.strip("*") for c in cells[1:]]
    return rows


def uncleared(folder):
    runs = json.loads((pathlib.Path(folder) / "results.json").read_text())["per_scenario"]
    return [sum(1 for s in runs if s["planners"][p.lower()]["completion_time_s"] >= EPISODE_S - 0.1)
            for p in PLANNERS]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="LABEL=DIR")
    ap.add_argument("--metrics", default="Action Accuracy (%),Collision-Free Rate (%),"
                    "Flow Efficiency (%),Avg. Time to Comp. (s)")
    ap.add_argument("--uncleared", action="store_true")
    args = ap.parse_args()
    runs = [r.split("=", 1) for r in args.runs]
    if args.uncleared:
        print("| Run | " + " | ".join(PLANNERS) + " |")
        print("|---|" + "---|" * len(PLANNERS))
        for label, folder in runs:
            print(f"| {label} | " + " | ".join(str(n) for n in uncleared(folder)) + " |")
        return
    tables = [whole_suite_rows(folder) for _, folder in runs]
    print("| Metric | Planner | " + " | ".join(label for label, _ in runs) + " |")
    print("|---|---|" + "---|" * len(runs))
    for metric in args.metrics.split(","):
        for i, planner in enumerate(PLANNERS):
            print(f"| {metric} | {planner} | " + " | ".join(t[metric][i] for t in tables) + " |")


if __name__ == "__main__":
    main()
