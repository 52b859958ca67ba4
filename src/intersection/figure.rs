//! A junction drawn as SVG, from the same geometry the service uses: its roads, box,
//! crosswalks, stop lines and every path through it, so that a description can be checked
//! by eye (`rowguard junction --svg`).

use super::{Layout, Path, Route};
use std::fmt::Write;

/// Pixels per metre and the half-width of the drawing, metres.
const SCALE: f64 = 12.0;
const HALF: f64 = 30.0;

fn px(p: (f64, f64)) -> (f64, f64) {
    (HALF * SCALE + p.0 * SCALE, HALF * SCALE - p.1 * SCALE)
}

fn polygon(out: &mut String, pts: &[(f64, f64)], style: &str) {
    let d: Vec<String> = pts
        .iter()
        .map(|&p| {
            let (x, y) = px(p);
            format!("{x:.1},{y:.1}")
        })
        .collect();
    let _ = writeln!(out, r#"<polygon points="{}" {style}/>"#, d.join(" "));
}

fn line(out: &mut String, a: (f64, f64), b: (f64, f64), style: &str) {
    let (a, b) = (px(a), px(b));
    let _ = writeln!(
        out,
        r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" {style}/>"#,
        a.0, a.1, b.0, b.1
    );
}

/// The SVG drawing of `layout`, titled `title`.
pub fn junction_svg(layout: &Layout, title: &str) -> String {
    let size = 2.0 * HALF * SCALE;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size}" font-family="DejaVu Sans, sans-serif" font-size="12">"#
    );
    out.push_str("<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n");
    // Roads: from the box's edge out, across their outbound and inbound lanes.
    let markings = layout.markings(HALF * 1.5);
    for m in &markings {
        polygon(&mut out, &m.road, r##"fill="#e4e4e4""##);
    }
    polygon(&mut out, layout.box_polygon(), r##"fill="#d6d6d6""##);
    for (arm, m) in layout.arms().zip(&markings) {
        // Lane markings: the centre line and the lines between lanes.
        let [a, b] = m.centre;
        line(&mut out, a, b, r##"stroke="#fff" stroke-width="2""##);
        for &[a, b] in &m.lane_lines {
            line(&mut out, a, b, r##"stroke="#fff" stroke-dasharray="6,6""##);
        }
        if let Some(outline) = &m.crosswalk {
            polygon(
                &mut out,
                outline,
                r##"fill="none" stroke="#6a6" stroke-width="1.5" stroke-dasharray="3,2""##,
            );
        }
        let [a, b] = m.stop_line;
        line(&mut out, a, b, r##"stroke="#c33" stroke-width="3""##);
        let (tx, ty) = px(arm.point(HALF - 8.0, arm.inbound_width() + 2.0));
        let sign = arm
            .control
            .map(|c| format!(" ({c:?})").to_lowercase())
            .unwrap_or_default();
        let _ = writeln!(
            out,
            r##"<text x="{tx:.1}" y="{ty:.1}" text-anchor="middle" fill="#333">{:?}{sign}, {:.0}°</text>"##,
            arm.approach,
            arm.out.1.atan2(arm.out.0).to_degrees().rem_euclid(360.0)
        );
    }
    // Every path, from 10 m before its line to its end.
    let colours = [
        ("#36c", Route::Straight),
        ("#c60", Route::Left),
        ("#393", Route::Right),
    ];
    for arm in layout.arms() {
        for (colour, route) in colours {
            if !layout.has_route(arm.approach, route) {
                continue;
            }
            let path = Path::new(layout, arm.approach, route);
            let mut pts = vec![path.position(-10.0)];
            pts.extend(path.points().iter().copied());
            let d: Vec<String> = pts
                .iter()
                .map(|&p| {
                    let (x, y) = px(p);
                    format!("{x:.1},{y:.1}")
                })
                .collect();
            let _ = writeln!(
                out,
                r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.2" opacity="0.8"/>"#,
                d.join(" ")
            );
        }
    }
    let _ = writeln!(
        out,
        r##"<text x="10" y="20" font-size="14" fill="#111">{title}</text>
<text x="10" y="38" fill="#555">{layout}</text>
<text x="10" y="56" fill="#555">paths: straight (blue), left (orange), right (green); red: stop lines; green dashes: crosswalks</text>"##
    );
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_drawing_shows_every_arm_and_path() {
        let svg = junction_svg(&Layout::default(), "built-in");
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 12);
        assert_eq!(svg.matches("stroke=\"#c33\"").count(), 4);
    }
}
