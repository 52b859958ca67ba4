#!/usr/bin/env python3
"""The share of a flame graph's samples under named functions.

Usage: scripts/flame_shares.py SVG NAME...

For each NAME, sums the samples of every frame of the inferno SVG whose function is
exactly NAME (a function reached by two paths has two frames) and prints its percentage
of all samples. docs/PERFORMANCE.md quotes the shares of scripts/flamegraph.sh's graphs.
"""
import html
import re
import sys

FRAME = re.compile(r"<title>([^<]*) \(([0-9,]+) samples, [0-9.]+%\)</title>")


def shares(svg, names):
    total, under = 0, {n: 0 for n in names}
    for title in FRAME.finditer(open(svg).read()):
        name, samples = html.unescape(title.group(1)), int(title.group(2).replace(",", ""))
        if name == "all":
            total = samples
        if name in under:
            under[name] += samples
    return {n: 100.0 * s / total for n, s in under.items()}


if __name__ == "__main__":
    for name, share in shares(sys.argv[1], sys.argv[2:]).items():
        print(f"{share:5.1f} %  {name}")
