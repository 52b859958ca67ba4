# Draws docs/figures/architecture.svg (python3 scripts/architecture_figure.py): the floors of src/, bottom up, and the pipeline of
# one session across them.
floors = [
    ("binaries", ["main.rs (rowguard)", "clients/loadgen", "examples/"]),
    ("evaluation", ["eval: suite, validate, fusion_report, report, figures"]),
    ("service | simulator", ["service: core, grpc, rest, settings, auth, tls", "sim: world, drivers, oracle, scenarios, sensors"]),
    ("session", ["pipeline: SessionPipeline, planner registry, SessionDefaults"]),
    ("stages", ["fusion", "perception", "planners", "safety"]),
    ("models", ["sensors (frames)", "pomdp (+ knowledge)", "belief"]),
    ("vocabulary", ["intersection: approaches, layout, paths, map, zones, rules, intents"]),
]
W, H, top, rowh, gap = 900, 40 + len(floors) * 78, 30, 56, 22
out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="DejaVu Sans, sans-serif" font-size="13">',
       '<rect width="100%" height="100%" fill="white"/>',
       '<defs><marker id="a" markerWidth="10" markerHeight="8" refX="9" refY="4" orient="auto"><path d="M0,0 L10,4 L0,8 z" fill="#555"/></marker></defs>',
       f'<text x="{W/2}" y="20" text-anchor="middle" font-size="15" font-weight="bold">The floors of src/: each imports only from the floors below</text>']
colors = ["#f2f2f2", "#fde9d9", "#e2efda", "#ddebf7", "#fff2cc", "#ede7f6", "#e7e6e6"]
for r, (name, boxes) in enumerate(floors):
    y = top + 10 + r * 78
    out.append(f'<text x="14" y="{y + rowh/2 + 5}" font-weight="bold" fill="#333">{name}</text>')
    x0, span = 170, W - 190
    bw = (span - (len(boxes) - 1) * 14) / len(boxes)
    for k, b in enumerate(boxes):
        x = x0 + k * (bw + 14)
        out.append(f'<rect x="{x:.0f}" y="{y}" width="{bw:.0f}" height="{rowh}" rx="8" fill="{colors[r]}" stroke="#777"/>')
        out.append(f'<text x="{x + bw/2:.0f}" y="{y + rowh/2 + 5}" text-anchor="middle">{b}</text>')
    if r + 1 < len(floors):
        out.append(f'<line x1="{W/2}" y1="{y + rowh + 2}" x2="{W/2}" y2="{y + 78 - 2}" stroke="#555" stroke-width="1.5" marker-end="url(#a)"/>')
out.append('</svg>')
open('docs/figures/architecture.svg', 'w').write('\n'.join(out) + '\n')
