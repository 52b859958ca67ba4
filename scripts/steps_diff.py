#!/usr/bin/env python3
"""Compare two `rowguard suite` outputs of the same suite and seed, decision by decision.

    scripts/steps_diff.py BEFORE_DIR AFTER_DIR

Prints, per planner: the scenarios whose steps differ (latency_s and simulations aside),
the GO decisions and the scenarios with an ego collision in each run, and every row of
table.md whose figures differ, processing and real-time rows aside (wall-clock figures).
Used for docs/RESULTS.md, "Regenerated for the full trial-sink fix".
"""
import csv
import json
import pathlib
import sys

IGNORED = ("latency_s", "simulations")
TIMING = ("Process. Time", "Real-Time")


def steps(folder):
    """{(planner, scenario): [step rows without the ignored columns]}."""
    out = {}
    with open(pathlib.Path(folder) / "steps.csv") as f:
        for row in csv.DictReader(f):
            key = (row["planner"], row["scenario"])
            out.setdefault(key, []).append({k: v for k, v in row.items() if k not in IGNORED})
    return out


def collisions(folder):
    """{planner: scenarios with an ego collision}."""
    runs = json.loads((pathlib.Path(folder) / "results.json").read_text())["per_scenario"]
    count = {}
    for s in runs:
        for name, p in s["planners"].items():
            count[name] = count.get(name, 0) + (p["ego_collisions"] > 0)
    return count


def table_rows(folder):
    """{(section, first cell): other cells} for every table row of table.md."""
    rows, section = {}, ""
    for line in (pathlib.Path(folder) / "table.md").read_text().splitlines():
        if line.startswith("#"):
            section = line.strip("# ")
        cells = [c.strip() for c in line.split("|")[1:-1]]
        if len(cells) >= 2 and cells[0] not in ("Metric", "Column") and set(cells[0]) - set("-"):
            rows[(section, cells[0])] = cells[1:]
    return rows


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    before, after = sys.argv[1:]
    a, b = steps(before), steps(after)
    ca, cb = collisions(before), collisions(after)
    for planner in sorted({p for p, _ in a}):
        keys = [k for k in a if k[0] == planner]
        changed = sorted((k[1] for k in keys if a[k] != b.get(k)), key=int)
        print(f"{planner}: steps differ in {len(changed)} of {len(keys)} scenarios {changed[:12]}")
        gos = [sum(r["chosen_action"] == "GO" for k in keys for r in x.get(k, [])) for x in (a, b)]
        print(f"  GO decisions {gos[0]} -> {gos[1]}; scenarios with a collision "
              f"{ca.get(planner, 0)} -> {cb.get(planner, 0)}")
    ta, tb = table_rows(before), table_rows(after)
    for key, cells in ta.items():
        if cells != tb.get(key) and not any(t in key[1] for t in TIMING):
            print(f"  table {key[0]} / {key[1]}: {cells} -> {tb.get(key)}")


if __name__ == "__main__":
    main()
