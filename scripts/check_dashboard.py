#!/usr/bin/env python3
"""Checks that every PromQL query of deploy/grafana/rowguard.json parses, with promtool:
each query (Grafana's variables replaced by values) becomes a recording rule of a
temporary rules file, and `promtool check rules` parses them all.

    python3 scripts/check_dashboard.py [--promtool PATH]
"""
import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
VARIABLES = {"$__rate_interval": "5m", "$__interval": "1m", "$job": ".*", "${job}": ".*"}


def queries(dashboard):
    for panel in dashboard["panels"]:
        for target in panel.get("targets", []):
            yield panel["title"], target["expr"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--promtool", default="promtool")
    args = parser.parse_args()
    dashboard = json.loads((ROOT / "deploy/grafana/rowguard.json").read_text())
    rules = []
    for i, (title, expr) in enumerate(queries(dashboard)):
        for k, v in VARIABLES.items():
            expr = expr.replace(k, v)
        if "$" in expr:
            sys.exit(f"{title}: an unknown Grafana variable in {expr!r}")
        rules.append({"record": f"dashboard:query_{i}", "expr": expr})
    # JSON is YAML: no YAML library needed.
    text = json.dumps({"groups": [{"name": "dashboard", "rules": rules}]}, indent=1)
    with tempfile.NamedTemporaryFile("w", suffix=".yaml") as f:
        f.write(text)
        f.flush()
        result = subprocess.run([args.promtool, "check", "rules", f.name],
                                capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"a dashboard query does not parse:\n{result.stdout}{result.stderr}")
    print(f"deploy/grafana/rowguard.json: {len(rules)} queries parse")


if __name__ == "__main__":
    main()
