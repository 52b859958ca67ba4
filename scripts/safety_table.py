#!/usr/bin/env python3
"""The table of docs/RESULTS.md's safety section from a suite run with the check and one
without it (the same suite, seed and planners).

    scripts/safety_table.py [--adversarial] CHECK_DIR NO_CHECK_DIR

Reads each DIR/table.md: the whole-suite table, the adversarial one (with
`--adversarial`, the stress suite's extra row) and the "Safety check" table.
"""
import argparse
import pathlib

PLANNERS = ["FSM", "QMDP", "POMCP", "DESPOT", "Oracle"]


def sections(folder):
    """{section title: {row name: [cells]}} of `folder`/table.md."""
    out, title = {}, None
    for line in (pathlib.Path(folder) / "table.md").read_text().splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip()
            out[title] = {}
        elif line.startswith("|") and title is not None and "---" not in line:
            cells = [c.strip().strip("*") for c in line.split("|")[1:-1]]
            out[title][cells[0]] = cells[1:]
    return out


def pick(tables, prefix):
    """The section whose title starts with `prefix`."""
    return next(rows for title, rows in tables.items() if title.startswith(prefix))


def metric(rows, name):
    return next(cells for row, cells in rows.items() if row[2:] == name)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--adversarial", action="store_true")
    ap.add_argument("check")
    ap.add_argument("no_check")
    a = ap.parse_args()
    on, off = sections(a.check), sections(a.no_check)
    whole_on = next(iter(on.values()))
    whole_off = next(iter(off.values()))
    safety_on = pick(on, "Safety check")
    safety_off = pick(off, "Safety check")

    def pair(name, bold=False):
        x, y = metric(whole_on, name), metric(whole_off, name)
        # The oracle column is the ceiling, not a planner's result: never bold.
        return [
            f"**{p}** / {q}" if bold and k < len(PLANNERS) - 1 else f"{p} / {q}"
            for k, (p, q) in enumerate(zip(x, y))
        ]

    rows = [
        ("Action accuracy (%), check / no check", pair("Action Accuracy (%)")),
        ("Intent accuracy (%)", pair("Intent Accuracy (%)")),
        ("**Collision-free (%)**", pair("Collision-Free Rate (%)", bold=True)),
    ]
    if a.adversarial:
        rows.append(("adversarial third", metric(pick(on, "Adversarial"), "Collision-Free Rate (%)")))
    rows += [
        ("Flow efficiency (%)", pair("Flow Efficiency (%)")),
        ("Time to completion (s)", pair("Avg. Time to Comp. (s)")),
        ("Overrides (% of decisions)", [safety_on[p][0] for p in PLANNERS]),
        (
            "by vehicles / pedestrians / unseen vehicles",
            [" / ".join(safety_on[p][1:4]) for p in PLANNERS],
        ),
        (
            "Uncleared (no check)",
            [f"{safety_on[p][4]} ({safety_off[p][4]})" for p in PLANNERS],
        ),
        (
            "Ego clear time / reference (s)",
            [safety_on[p][5].replace("x)", "×)") for p in PLANNERS],
        ),
    ]
    print("| Metric | " + " | ".join(PLANNERS) + " |")
    print("|---" * (1 + len(PLANNERS)) + "|")
    for name, cells in rows:
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
