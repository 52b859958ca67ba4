# Draws docs/figures/junction-frame.svg (python3 scripts/junction_figure.py): the junction
# frame of the API (origin at the centre, x east, y north), the four approaches with their
# inbound lanes and stop lines, and the points of a body a frame's positions refer to.
S, C = 9.0, 360  # pixels per metre, centre pixel
lane, stop, band = 3.5, 7.5, (3.5, 6.5)
def px(x, y):
    return C + x * S, C - y * S
out = ['<svg xmlns="http://www.w3.org/2000/svg" width="720" height="720" font-family="DejaVu Sans, sans-serif" font-size="12">',
       '<rect width="100%" height="100%" fill="white"/>',
       '<defs><marker id="a" markerWidth="10" markerHeight="8" refX="9" refY="4" orient="auto"><path d="M0,0 L10,4 L0,8 z" fill="#333"/></marker></defs>']
# roads
for (x0, y0, x1, y1) in [(-40, -lane, 40, lane), (-lane, -40, lane, 40)]:
    a, b = px(x0, y1); c, d = px(x1, y0)
    out.append(f'<rect x="{a}" y="{b}" width="{c-a}" height="{d-b}" fill="#e8e8e8"/>')
# centre lines, stop lines and crosswalks per approach
for name, (ox, oy) in {"north": (0, 1), "east": (1, 0), "south": (0, -1), "west": (-1, 0)}.items():
    rx, ry = -oy, ox  # across the road, toward its inbound lane
    a = px(ox * band[1], oy * band[1]); b = px(ox * 40, oy * 40)
    out.append(f'<line x1="{a[0]}" y1="{a[1]}" x2="{b[0]}" y2="{b[1]}" stroke="#999" stroke-dasharray="6,4"/>')
    for d in band:
        p = px(ox * d - rx * lane, oy * d - ry * lane); q = px(ox * d + rx * lane, oy * d + ry * lane)
        out.append(f'<line x1="{p[0]}" y1="{p[1]}" x2="{q[0]}" y2="{q[1]}" stroke="#6a6" stroke-width="1.5"/>')
    # The stop line spans the inbound lane: the right half of the road for traffic heading
    # in, which is (-oy, ox) from the road's axis.
    p = px(ox * stop, oy * stop); q = px(ox * stop - oy * lane, oy * stop + ox * lane)
    out.append(f'<line x1="{p[0]}" y1="{p[1]}" x2="{q[0]}" y2="{q[1]}" stroke="#c33" stroke-width="3"/>')
    t = px(ox * 30 - oy * 6.5, oy * 30 + ox * 6.5)
    out.append(f'<text x="{t[0]}" y="{t[1]}" text-anchor="middle" fill="#333">{name} approach</text>')
# axes
o = px(0, 0); ex = px(12, 0); ny = px(0, 12)
out.append(f'<line x1="{o[0]}" y1="{o[1]}" x2="{ex[0]}" y2="{ex[1]}" stroke="#333" stroke-width="2" marker-end="url(#a)"/>')
out.append(f'<line x1="{o[0]}" y1="{o[1]}" x2="{ny[0]}" y2="{ny[1]}" stroke="#333" stroke-width="2" marker-end="url(#a)"/>')
out.append(f'<text x="{ex[0]+6}" y="{ex[1]+4}">x (east)</text><text x="{ny[0]+6}" y="{ny[1]}">y (north)</text>')
# the ego on the south approach, inbound lane x = +1.75, front 0.5 m short of the line
front, length, overhang = -8.0, 4.5, 1.0
rear = front - length
a = px(1.75 - 0.9, front); b = px(1.75 + 0.9, rear)
out.append(f'<rect x="{a[0]}" y="{a[1]}" width="{b[0]-a[0]}" height="{b[1]-a[1]}" fill="#9cf" stroke="#36c"/>')
for label, y, colour in [("front", front, "#c33"), ("centre", front - length / 2, "#36c"), ("rear axle (base_link)", rear + overhang, "#c90")]:
    p = px(1.75, y)
    out.append(f'<circle cx="{p[0]}" cy="{p[1]}" r="4" fill="{colour}"/>')
    out.append(f'<text x="{p[0]+14}" y="{p[1]+4}" fill="{colour}">{label}</text>')
note = [("Positions: metres in the junction frame (origin at the centre).", 640),
        ("Stop lines (red) 7.5 m out, crosswalks (green) 3.5-6.5 m, lanes 3.5 m.", 658),
        ("An object's x, y is its body centre; the ego's, its stated reference point.", 676),
        ("Traffic keeps right: the inbound lane is the right half of each road.", 694)]
for text, y in note:
    out.append(f'<text x="20" y="{y}" fill="#333">{text}</text>')
out.append('</svg>')
open('docs/figures/junction-frame.svg', 'w').write('\n'.join(out) + '\n')
