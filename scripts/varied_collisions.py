"""Lists the scenarios of a suite run where a planner collided, with the scenario's
description (python3 scripts/varied_collisions.py out/varied)."""
import json
import sys

run = json.load(open(sys.argv[1] + "/results.json"))
for s in run["per_scenario"]:
    hit = [p for p, m in s["planners"].items() if m["ego_collisions"] > 0]
    if hit:
        print(s["scenario"], ",".join(sorted(hit)), "|", s["description"])
