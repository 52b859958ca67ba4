//! The paths vehicles follow through the intersection, and which paths conflict.
//!
//! The frame has its origin at the centre of a four-way intersection, `x` east and `y`
//! north; traffic keeps right. Each road has one lane in and one lane out, `lane_width`
//! wide, so the box is `2·lane_width` square. On each approach a crosswalk lies between the
//! stop line and the box. A vehicle's path is a polyline parameterised by arc length `s`:
//! `s = 0` at its stop line, negative before it; the path runs through the box to the end
//! of the exit crosswalk.

use super::{Approach, Layout, Route};

/// A path through the intersection, sampled every `STEP` metres.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    /// Where it starts.
    pub from: Approach,
    /// Its route.
    pub route: Route,
    points: Vec<(f64, f64)>,
    /// Arc length at which the path enters the box.
    pub box_entry: f64,
    /// Arc length at which it leaves the box.
    pub box_exit: f64,
    /// Arc length past the exit crosswalk: a vehicle whose rear is past it has cleared.
    pub end: f64,
    /// `[start, end]` arc lengths on the entry crosswalk.
    pub entry_crosswalk: (f64, f64),
    /// `[start, end]` arc lengths on the exit crosswalk.
    pub exit_crosswalk: (f64, f64),
}

/// Spacing of a path's sample points, metres.
pub const STEP: f64 = 0.25;

impl Path {
    /// The path from `from` along `route` in `layout`.
    pub fn new(layout: &Layout, from: Approach, route: Route) -> Path {
        let w = layout.lane_width;
        let stop = layout.stop_line();
        let (cw_near, cw_far) = layout.crosswalk_band();
        let exit = route.exit(from);
        // Lane centres: inbound on `from` and outbound on `exit`, in the frame where the
        // vehicle comes from the north heading south, then rotated.
        let rot = from.index();
        let local = |x: f64, y: f64| rotate(x, y, rot);
        let mut pts: Vec<(f64, f64)> = Vec::new();
        // Entry: from the stop line to the box edge on x = -w/2.
        let entry_len = stop - layout.half_box();
        let mut s = 0.0;
        while s < entry_len {
            pts.push(local(-w / 2.0, stop - s));
            s += STEP;
        }
        let box_entry = entry_len;
        let inside: Vec<(f64, f64)> = match route {
            Route::Straight => {
                let len = 2.0 * layout.half_box();
                sample(len, |u| local(-w / 2.0, layout.half_box() - u * len))
            }
            Route::Right => {
                // Quarter circle about the box's north-west corner (-h, h), radius h - w/2.
                let h = layout.half_box();
                let r = h - w / 2.0;
                let len = std::f64::consts::FRAC_PI_2 * r;
                sample(len, |u| {
                    let a = u * std::f64::consts::FRAC_PI_2;
                    local(-h + r * a.cos(), h - r * a.sin())
                })
            }
            Route::Left => {
                // Quarter circle about the box's north-east corner (h, h), radius h + w/2.
                let h = layout.half_box();
                let r = h + w / 2.0;
                let len = std::f64::consts::FRAC_PI_2 * r;
                sample(len, |u| {
                    let a = u * std::f64::consts::FRAC_PI_2;
                    local(h - r * a.cos(), h - r * a.sin())
                })
            }
        };
        let box_len = (inside.len() as f64 - 1.0) * STEP;
        pts.extend(inside.iter());
        let box_exit = box_entry + box_len;
        // Exit: along the outbound lane of `exit` to past its crosswalk plus a margin.
        let (ox, oy) = exit.outward();
        let (px, py) = (oy, -ox); // the outbound lane is on the right of a leaving vehicle
        let out_len = layout.path_end_distance() - layout.half_box();
        let mut u = STEP;
        while u <= out_len + 1e-9 {
            let d = layout.half_box() + u;
            pts.push((ox * d + px * w / 2.0, oy * d + py * w / 2.0));
            u += STEP;
        }
        let end = box_exit + out_len;
        Path {
            from,
            route,
            points: pts,
            box_entry,
            box_exit,
            end,
            entry_crosswalk: (stop - cw_far, stop - cw_near),
            exit_crosswalk: (
                box_exit + (cw_near - layout.half_box()),
                box_exit + (cw_far - layout.half_box()),
            ),
        }
    }

    /// Position at arc length `s` (before the stop line, the path extends straight back).
    pub fn position(&self, s: f64) -> (f64, f64) {
        if s <= 0.0 {
            let (x0, y0) = self.points[0];
            let (x1, y1) = self.points[1];
            let (dx, dy) = ((x1 - x0) / STEP, (y1 - y0) / STEP);
            return (x0 + dx * s, y0 + dy * s);
        }
        let i = (s / STEP).floor() as usize;
        if i + 1 >= self.points.len() {
            let n = self.points.len();
            let (x0, y0) = self.points[n - 2];
            let (x1, y1) = self.points[n - 1];
            let extra = s - (n - 1) as f64 * STEP;
            let (dx, dy) = ((x1 - x0) / STEP, (y1 - y0) / STEP);
            return (x1 + dx * extra, y1 + dy * extra);
        }
        let f = s / STEP - i as f64;
        let (x0, y0) = self.points[i];
        let (x1, y1) = self.points[i + 1];
        (x0 + (x1 - x0) * f, y0 + (y1 - y0) * f)
    }

    /// Whether this path crosses the crosswalk on `road` (its entry or its exit road).
    pub fn crosswalk_span(&self, road: Approach) -> Option<(f64, f64)> {
        if road == self.from {
            Some(self.entry_crosswalk)
        } else if road == self.route.exit(self.from) {
            Some(self.exit_crosswalk)
        } else {
            None
        }
    }
}

fn rotate(x: f64, y: f64, quarter_turns_clockwise: usize) -> (f64, f64) {
    let mut p = (x, y);
    for _ in 0..quarter_turns_clockwise % 4 {
        // Clockwise by 90°: (x, y) -> (y, -x).
        p = (p.1, -p.0);
    }
    p
}

fn sample(len: f64, f: impl Fn(f64) -> (f64, f64)) -> Vec<(f64, f64)> {
    let n = (len / STEP).round().max(1.0) as usize;
    (0..=n).map(|i| f(i as f64 / n as f64)).collect()
}

/// Where two paths come close enough for their vehicles to collide.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConflictPoint {
    /// Arc length on the first path.
    pub s_a: f64,
    /// Arc length on the second path.
    pub s_b: f64,
}

/// Centre-to-centre distance below which two vehicles' paths are said to conflict.
pub const CONFLICT_DISTANCE: f64 = 2.5;

/// The first point where paths `a` and `b` come within [`CONFLICT_DISTANCE`] inside the
/// box or on its exit (where merging paths meet), if they do; paths from the same approach
/// never conflict (they queue).
pub fn conflict(a: &Path, b: &Path) -> Option<ConflictPoint> {
    if a.from == b.from {
        return None;
    }
    let mut best: Option<(f64, ConflictPoint)> = None;
    let start_a = (a.box_entry / STEP) as usize;
    let start_b = (b.box_entry / STEP) as usize;
    for (i, pa) in a.points.iter().enumerate().skip(start_a) {
        for (j, pb) in b.points.iter().enumerate().skip(start_b) {
            let d = ((pa.0 - pb.0).powi(2) + (pa.1 - pb.1).powi(2)).sqrt();
            if d < CONFLICT_DISTANCE {
                let cp = ConflictPoint {
                    s_a: i as f64 * STEP,
                    s_b: j as f64 * STEP,
                };
                // The earliest meeting along both paths.
                let key = cp.s_a + cp.s_b;
                if best.is_none_or(|(k, _)| key < k) {
                    best = Some((key, cp));
                }
            }
        }
    }
    best.map(|(_, cp)| cp)
}

/// The conflict points of every pair of (approach, route) paths, computed once.
#[derive(Clone, Debug)]
pub struct ConflictTable {
    layout: Layout,
    paths: Vec<Path>,
    points: Vec<Option<ConflictPoint>>,
}

impl ConflictTable {
    /// Builds every path of `layout` and their pairwise conflicts.
    pub fn new(layout: &Layout) -> Self {
        let paths: Vec<Path> = Approach::ALL
            .iter()
            .flat_map(|&a| Route::ALL.iter().map(move |&r| (a, r)))
            .map(|(a, r)| Path::new(layout, a, r))
            .collect();
        let n = paths.len();
        let mut points = vec![None; n * n];
        for i in 0..n {
            for j in i..n {
                let c = conflict(&paths[i], &paths[j]);
                points[i * n + j] = c;
                points[j * n + i] = c.map(|c| ConflictPoint {
                    s_a: c.s_b,
                    s_b: c.s_a,
                });
            }
        }
        ConflictTable {
            layout: layout.clone(),
            paths,
            points,
        }
    }

    /// The layout the paths run through.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    fn key(from: Approach, route: Route) -> usize {
        from.index() * 3 + route.index()
    }

    /// The path from `from` along `route`.
    pub fn path(&self, from: Approach, route: Route) -> &Path {
        &self.paths[Self::key(from, route)]
    }

    /// Where the path `(a, ra)` meets `(b, rb)`, `s_a` on the first.
    pub fn conflict(
        &self,
        a: Approach,
        ra: Route,
        b: Approach,
        rb: Route,
    ) -> Option<ConflictPoint> {
        self.points[Self::key(a, ra) * self.paths.len() + Self::key(b, rb)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_start_at_the_stop_line_and_end_on_the_exit_road() {
        let layout = Layout::default();
        for a in Approach::ALL {
            for r in Route::ALL {
                let p = Path::new(&layout, a, r);
                let (x, y) = p.position(0.0);
                let (ox, oy) = a.outward();
                assert!(
                    (x * ox + y * oy - layout.stop_line()).abs() < 1e-9,
                    "{a:?} {r:?}"
                );
                let (ex, ey) = p.position(p.end);
                let (xo, yo) = r.exit(a).outward();
                assert!(
                    ex * xo + ey * yo > layout.crosswalk_band().1,
                    "{a:?} {r:?} ends on its exit road"
                );
                // Before the line, the path runs straight back up the approach.
                let (bx, by) = p.position(-10.0);
                assert!((bx * ox + by * oy - layout.stop_line() - 10.0).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn the_classic_conflicts() {
        let t = ConflictTable::new(&Layout::default());
        use Approach::*;
        use Route::*;
        // Crossing straights conflict; opposite straights do not.
        assert!(t.conflict(North, Straight, East, Straight).is_some());
        assert!(t.conflict(North, Straight, South, Straight).is_none());
        // A left turn crosses oncoming straight traffic.
        assert!(t.conflict(North, Left, South, Straight).is_some());
        // Right turns from opposite roads never meet; a right turn merges with traffic
        // going straight into the same exit.
        assert!(t.conflict(North, Right, South, Right).is_none());
        assert!(t.conflict(North, Right, East, Straight).is_some());
        assert!(t.conflict(North, Right, South, Straight).is_none());
        // The table is symmetric up to swapping the two arc lengths.
        let ab = t.conflict(North, Left, South, Straight).unwrap();
        let ba = t.conflict(South, Straight, North, Left).unwrap();
        assert_eq!((ab.s_a, ab.s_b), (ba.s_b, ba.s_a));
    }

    #[test]
    fn crosswalk_spans_lie_between_line_and_box() {
        let layout = Layout::default();
        let p = Path::new(&layout, Approach::West, Route::Left);
        let (a, b) = p.entry_crosswalk;
        assert!(a > 0.0 && b <= p.box_entry + 1e-9);
        let (c, d) = p.exit_crosswalk;
        assert!(c >= p.box_exit - 1e-9 && d < p.end);
        assert_eq!(p.crosswalk_span(Approach::North), Some(p.exit_crosswalk));
        assert_eq!(p.crosswalk_span(Approach::West), Some(p.entry_crosswalk));
        assert_eq!(p.crosswalk_span(Approach::East), None);
    }
}
