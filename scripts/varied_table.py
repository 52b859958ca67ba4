#!/usr/bin/env python3
"""Tables of a `rowguard suite --suite varied` run by junction family and by rule set, and
its targets (docs/RESULTS.md, "The varied suite").

    scripts/varied_table.py DIR [--paper60 DIR]

Per group and planner: scenarios, action accuracy over the scored steps (DIR/steps.csv),
the share of scenarios without an ego collision, and how many the planner left uncleared
at the 60 s cap. The targets: every scenario the oracle clears within 40 s is cleared
within 60 s; every planner at least 97 % collision-free; action accuracy within 3 points of
paper60 (with --paper60, the whole-suite accuracy of that run's table.md).
"""
import argparse
import collections
import csv
import json
import pathlib
import re

PLANNERS = ["fsm", "qmdp", "pomcp", "despot", "oracle"]
CAP_S = 60.0


def load(folder):
    folder = pathlib.Path(folder)
    runs = json.loads((folder / "results.json").read_text())["per_scenario"]
    steps = collections.defaultdict(lambda: [0, 0])  # (scenario, planner) -> [right, scored]
    with open(folder / "steps.csv") as f:
        for row in csv.DictReader(f):
            if row["scored"] == "true":
                key = (int(row["scenario"]), row["planner"])
                steps[key][0] += row["true_action"] == row["chosen_action"]
                steps[key][1] += 1
    return runs, steps


def family(description):
    m = re.match(r"\[([^\]]+)\]", description)
    return m.group(1) if m else "built-in"


def rule_set(description):
    for name in ["uncontrolled", "all-way stop", "right before left",
                 "priority road north-south", "priority road east-west"]:
        if name + ";" in description:
            return name
    return "?"


def table(title, groups, runs, steps):
    print(f"\n{title}\n")
    print("| group | scenarios | " + " | ".join(p.upper() if p != "oracle" else "Oracle"
                                              for p in PLANNERS) + " |")
    print("|---|---|" + "---|" * len(PLANNERS))
    for name in sorted(groups):
        members = groups[name]
        cells = []
        for p in PLANNERS:
            right = sum(steps[(s["scenario"], p)][0] for s in members)
            scored = sum(steps[(s["scenario"], p)][1] for s in members)
            free = sum(1 for s in members if s["planners"][p]["ego_collisions"] == 0)
            stuck = sum(1 for s in members
                        if s["planners"][p]["completion_time_s"] >= CAP_S - 0.1)
            acc = 100.0 * right / max(scored, 1)
            cells.append(f"{acc:.1f} / {100.0 * free / len(members):.1f} / {stuck}")
        print(f"| {name} | {len(members)} | " + " | ".join(cells) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--paper60")
    args = ap.parse_args()
    runs, steps = load(args.run)
    by_family = collections.defaultdict(list)
    by_rule = collections.defaultdict(list)
    for s in runs:
        by_family[family(s["description"])].append(s)
        by_rule[rule_set(s["description"])].append(s)
    print("Cells: action accuracy (%) / collision-free (%) / scenarios not cleared at 60 s.")
    table("By junction family", by_family, runs, steps)
    table("By rule set", by_rule, runs, steps)
    table("All", {"all": runs}, runs, steps)
    print("\nTargets\n")
    paper = {}
    if args.paper60:
        text = (pathlib.Path(args.paper60) / "table.md").read_text().split("## Adversarial")[0]
        for line in text.splitlines():
            cells = [c.strip().strip("*") for c in line.split("|")[1:-1]]
            if cells and cells[0].endswith("Action Accuracy (%)"):
                paper = dict(zip(PLANNERS, map(float, cells[1:])))
    print("| planner | deadlocks (oracle clears ≤ 40 s, planner not at 60 s) | collision-free (%) ≥ 97 | action accuracy (%) | paper60 | within 3 points |")
    print("|---|---|---|---|---|---|")
    for p in PLANNERS[:-1]:
        deadlocks = sum(1 for s in runs
                        if s["planners"]["oracle"]["completion_time_s"] <= 40.0
                        and s["planners"][p]["completion_time_s"] >= CAP_S - 0.1)
        free = 100.0 * sum(1 for s in runs if s["planners"][p]["ego_collisions"] == 0) / len(runs)
        right = sum(steps[(s["scenario"], p)][0] for s in runs)
        scored = sum(steps[(s["scenario"], p)][1] for s in runs)
        acc = 100.0 * right / max(scored, 1)
        ref = paper.get(p)
        within = "–" if ref is None else ("yes" if acc >= ref - 3.0 else "no")
        print(f"| {p.upper()} | {deadlocks} | {free:.1f} {'yes' if free >= 97.0 else 'no'} | "
              f"{acc:.1f} | {ref if ref is not None else '–'} | {within} |")


if __name__ == "__main__":
    main()
