//! The paths vehicles follow through the junction, and which paths conflict.
//!
//! A vehicle's path is a polyline parameterised by arc length `s`: `s = 0` at its stop
//! line, negative before it (where it runs straight back up its lane). From the line it
//! runs along its inbound lane to the box's edge, through the box to its exit lane, and
//! along that past the exit crosswalk. Inside the box the path is a straight line where
//! the lanes line up, else a straight stretch and a circular arc tangent to both lanes
//! (a quarter circle at a right-angled junction), else a cubic curve.
//!
//! With several lanes, a far-side turn (left under right-hand traffic) keeps to the lane
//! next to the centre line, a near-side turn to the kerb lane, and straight traffic to the
//! middle lane (rounding towards the centre line); each leaves by the matching lane.

use super::{Approach, Layout, Route, TrafficSide};
use std::sync::Arc;

/// A path through the intersection, sampled every `STEP` metres.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    /// Where it starts.
    pub from: Approach,
    /// Its route.
    pub route: Route,
    /// Shared by its clones: every session's safety corridor holds its junction's paths,
    /// and a clone costs a count, not a copy.
    points: Arc<[(f64, f64)]>,
    /// The largest distance between two neighbouring points: how far the distance to a
    /// point can shrink from one point to the next, which lets [`Path::project`] skip
    /// points that cannot be the nearest.
    gap: f64,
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

/// The lanes a route takes, in and out (0 next to the centre line).
fn lanes(layout: &Layout, from: Approach, route: Route) -> (u32, u32) {
    let (a_in, a_out) = (layout.arm(from), layout.arm(route.exit(from)));
    let far_turn = match layout.traffic() {
        TrafficSide::Right => Route::Left,
        TrafficSide::Left => Route::Right,
    };
    if route == far_turn {
        (0, 0)
    } else if route == Route::Straight {
        let k = (a_in.lanes_in - 1) / 2;
        (k, k.min(a_out.lanes_out - 1))
    } else {
        (a_in.lanes_in - 1, a_out.lanes_out - 1)
    }
}

/// A curve through the box as a function of the fraction of its length.
type Curve = Box<dyn Fn(f64) -> (f64, f64)>;

fn cross(a: (f64, f64), b: (f64, f64)) -> f64 {
    a.0 * b.1 - a.1 * b.0
}

/// The path through the box from `p0` heading `h0` to `p1` heading `h1`, as a function of
/// the fraction `u` of its length, and that length.
fn through_box(p0: (f64, f64), h0: (f64, f64), p1: (f64, f64), h1: (f64, f64)) -> (f64, Curve) {
    let d = (p1.0 - p0.0, p1.1 - p0.1);
    let det = cross(h0, h1);
    if det.abs() < 1e-9 {
        if cross(h0, d).abs() < 1e-9 && d.0 * h0.0 + d.1 * h0.1 > 0.0 {
            // The lanes line up: straight across.
            let len = d.0.hypot(d.1);
            return (
                len,
                Box::new(move |u| (p0.0 + u * len * h0.0, p0.1 + u * len * h0.1)),
            );
        }
        return bezier(p0, h0, p1, h1);
    }
    // Where the two lanes' lines meet: p0 + t0·h0 = p1 − t1·h1.
    let t0 = cross(d, h1) / det;
    let t1 = cross(h0, d) / det;
    if t0 <= 0.05 || t1 <= 0.05 {
        return bezier(p0, h0, p1, h1);
    }
    let t = t0.min(t1);
    let dot = h0.0 * h1.0 + h0.1 * h1.1;
    // The arc tangent to both lines `t` before and after their meeting: its radius is
    // t·tan(φ/2)⁻¹, with tan(φ/2) = |h0 × h1| / (1 + h0·h1).
    let r = t * (1.0 + dot) / det.abs();
    let phi = dot.clamp(-1.0, 1.0).acos();
    let first = t0 - t;
    let last = t1 - t;
    let arc = r * phi;
    let len = first + arc + last;
    let a = (p0.0 + first * h0.0, p0.1 + first * h0.1);
    let left = det > 0.0;
    // The arc's centre, on the turning side of the first line.
    let n = if left { (-h0.1, h0.0) } else { (h0.1, -h0.0) };
    let c = (a.0 + r * n.0, a.1 + r * n.1);
    let v0 = (a.0 - c.0, a.1 - c.1);
    let b = (p1.0 - last * h1.0, p1.1 - last * h1.1);
    let pure_arc = first == 0.0 && last == 0.0;
    let at = move |u: f64| {
        let ell = u * len;
        if !pure_arc && ell < first {
            return (p0.0 + ell * h0.0, p0.1 + ell * h0.1);
        }
        if !pure_arc && ell > first + arc {
            let e = ell - first - arc;
            return (b.0 + e * h1.0, b.1 + e * h1.1);
        }
        let frac = if pure_arc { u } else { (ell - first) / arc };
        let angle = frac * phi;
        let (sn, cs) = angle.sin_cos();
        if left {
            (c.0 + (v0.0 * cs - v0.1 * sn), c.1 + (v0.0 * sn + v0.1 * cs))
        } else {
            (
                c.0 + (v0.0 * cs + v0.1 * sn),
                c.1 + (-v0.0 * sn + v0.1 * cs),
            )
        }
    };
    (len, Box::new(at))
}

/// A cubic curve from `p0` heading `h0` to `p1` heading `h1`, for lanes that neither line
/// up nor meet ahead of both ends; sampled by its parameter (nearly uniform in length).
fn bezier(p0: (f64, f64), h0: (f64, f64), p1: (f64, f64), h1: (f64, f64)) -> (f64, Curve) {
    let k = (p1.0 - p0.0).hypot(p1.1 - p0.1) / 3.0;
    let c0 = (p0.0 + k * h0.0, p0.1 + k * h0.1);
    let c1 = (p1.0 - k * h1.0, p1.1 - k * h1.1);
    let at = move |u: f64| {
        let w = 1.0 - u;
        let (a, b, c, d) = (w * w * w, 3.0 * w * w * u, 3.0 * w * u * u, u * u * u);
        (
            a * p0.0 + b * c0.0 + c * c1.0 + d * p1.0,
            a * p0.1 + b * c0.1 + c * c1.1 + d * p1.1,
        )
    };
    let len: f64 = (0..100)
        .map(|i| {
            let (p, q) = (at(i as f64 / 100.0), at((i + 1) as f64 / 100.0));
            (q.0 - p.0).hypot(q.1 - p.1)
        })
        .sum();
    (len, Box::new(at))
}

impl Path {
    /// The path from `from` along `route` in `layout` (where the junction lacks one of
    /// the two arms, the path runs through its nominal geometry, and nothing uses it).
    pub fn new(layout: &Layout, from: Approach, route: Route) -> Path {
        let exit = route.exit(from);
        let (a_in, a_out) = (layout.arm(from), layout.arm(exit));
        let (k_in, k_out) = lanes(layout, from, route);
        let (off_in, off_out) = (a_in.inbound_lane(k_in), a_out.outbound_lane(k_out));
        let stop = a_in.stop_line;
        let (cw_near, cw_far) = a_in.crosswalk_band();
        let mut pts: Vec<(f64, f64)> = Vec::new();
        // Entry: from the stop line to the box's edge along the inbound lane.
        let entry_len = stop - a_in.box_edge;
        let mut s = 0.0;
        while s < entry_len {
            pts.push(a_in.point(stop - s, off_in));
            s += STEP;
        }
        let box_entry = entry_len;
        let h0 = (-a_in.out.0, -a_in.out.1);
        let p0 = a_in.point(a_in.box_edge, off_in);
        let p1 = a_out.point(a_out.box_edge, off_out);
        let (len, at) = through_box(p0, h0, p1, a_out.out);
        let inside = sample(len, at);
        let box_len = (inside.len() as f64 - 1.0) * STEP;
        pts.extend(inside.iter());
        let box_exit = box_entry + box_len;
        // Exit: along the outbound lane past its crosswalk plus a margin.
        let out_len = a_out.path_end_distance() - a_out.box_edge;
        let mut u = STEP;
        while u <= out_len + 1e-9 {
            pts.push(a_out.point(a_out.box_edge + u, off_out));
            u += STEP;
        }
        let end = box_exit + out_len;
        let (x_near, x_far) = a_out.crosswalk_band();
        let gap = pts
            .windows(2)
            .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
            .fold(0.0, f64::max);
        Path {
            from,
            route,
            gap,
            points: pts.into(),
            box_entry,
            box_exit,
            end,
            entry_crosswalk: (stop - cw_far, stop - cw_near),
            exit_crosswalk: (
                box_exit + (x_near - a_out.box_edge),
                box_exit + (x_far - a_out.box_edge),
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

    /// Where `p` lies along the path: `(s, offset, tangent)`, the arc length of the
    /// nearest point (negative before the stop line, where the path runs straight back up
    /// its lane), the distance from it, and the path's unit direction there.
    pub fn project(&self, p: (f64, f64)) -> (f64, f64, (f64, f64)) {
        let i = self.nearest(p);
        let n = self.points.len();
        let (a, b) = if i + 1 < n {
            (self.points[i], self.points[i + 1])
        } else {
            (self.points[n - 2], self.points[n - 1])
        };
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len = dx.hypot(dy).max(1e-12);
        let t = (dx / len, dy / len);
        let base = if i + 1 < n { i } else { n - 2 };
        // Along the segment from its start (which may run before the first point or past
        // the last one: the path's straight extensions).
        let u = (p.0 - a.0) * t.0 + (p.1 - a.1) * t.1;
        let u = if (i == 0 && u < 0.0) || i + 1 >= n {
            u
        } else {
            u.clamp(-STEP, STEP)
        };
        let s = base as f64 * STEP + u;
        let q = (a.0 + t.0 * u, a.1 + t.1 * u);
        (s, (q.0 - p.0).hypot(q.1 - p.1), t)
    }

    /// The index of the sample point nearest `p`, the first of equals: what a scan of
    /// every point finds, but points that the distance to the last one looked at shows
    /// cannot be as near as the nearest so far are skipped (the distance changes by at
    /// most `gap` from one point to the next).
    fn nearest(&self, p: (f64, f64)) -> usize {
        let d2 = |q: &(f64, f64)| (q.0 - p.0).powi(2) + (q.1 - p.1).powi(2);
        let points = &self.points;
        if !(p.0.is_finite() && p.1.is_finite() && self.gap > 0.0) {
            return scan_nearest(points, p);
        }
        // The nearest is chosen on squared distances, as the scan chooses it (a square root
        // can round two of them to one distance and so change the first of equals); the
        // distance itself bounds the skip.
        let (mut best, mut best_d2) = (0, d2(&points[0]));
        let mut best_d = best_d2.sqrt();
        let mut i = 1;
        while i < points.len() {
            let d2_i = d2(&points[i]);
            let d_i = d2_i.sqrt();
            if d2_i < best_d2 {
                (best, best_d2, best_d) = (i, d2_i, d_i);
            }
            // Point i + m lies at least d_i - m·gap away: farther than the nearest so far
            // (with a margin for rounding) while m·gap < d_i - best_d - NEAREST_MARGIN.
            let room = (d_i - best_d - NEAREST_MARGIN) / self.gap;
            let skip = if room > 1.0 {
                (room.ceil() as usize - 1).min(points.len())
            } else {
                0
            };
            i += 1 + skip;
        }
        best
    }

    /// The sample points, every [`STEP`] metres from the stop line (for drawing).
    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }
}

/// What [`Path::project`]'s skipping leaves to rounding, metres: a point is skipped only
/// when it must lie this much farther than the nearest so far.
const NEAREST_MARGIN: f64 = 1e-6;

/// The index of the point of `points` nearest `p`, the first of equals, by looking at every
/// one.
fn scan_nearest(points: &[(f64, f64)], p: (f64, f64)) -> usize {
    let d2 = |q: &(f64, f64)| (q.0 - p.0).powi(2) + (q.1 - p.1).powi(2);
    points
        .iter()
        .enumerate()
        .min_by(|a, b| d2(a.1).total_cmp(&d2(b.1)))
        .map_or(0, |(i, _)| i)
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
        let real = |p: &Path| layout.has_route(p.from, p.route);
        for i in 0..n {
            for j in i..n {
                let c = if real(&paths[i]) && real(&paths[j]) {
                    conflict(&paths[i], &paths[j])
                } else {
                    None
                };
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

    /// The nearest point with skipping is the one a scan of every point finds, first of
    /// equals included: near and far from every path of junctions of several shapes, on
    /// the points, halfway between two, and at absurd coordinates.
    #[test]
    fn nearest_point_is_the_one_a_full_scan_finds() {
        use crate::intersection::{ArmSpec, JunctionSpec};
        use rand::RngExt;
        let skewed = Layout::new(&JunctionSpec {
            traffic: Some(TrafficSide::Left),
            arms: Some(
                [
                    (Approach::North, 100.0),
                    (Approach::East, 20.0),
                    (Approach::South, 280.0),
                    (Approach::West, 200.0),
                ]
                .iter()
                .map(|&(a, h)| ArmSpec {
                    heading_deg: Some(h),
                    ..ArmSpec::new(a)
                })
                .collect(),
            ),
            ..JunctionSpec::default()
        })
        .expect("a valid junction");
        let mut rng = crate::rng::rng_from_seed(3);
        let mut looked = 0;
        for layout in [Layout::default(), skewed] {
            for a in Approach::ALL {
                for r in Route::ALL {
                    let path = Path::new(&layout, a, r);
                    let pts = path.points();
                    let mut probes: Vec<(f64, f64)> = pts.to_vec();
                    probes.extend(
                        pts.windows(2)
                            .map(|w| ((w[0].0 + w[1].0) / 2.0, (w[0].1 + w[1].1) / 2.0)),
                    );
                    for _ in 0..2000 {
                        let scale = [3.0, 30.0, 300.0][rng.random_range(0..3)];
                        probes.push((
                            rng.random_range(-scale..scale),
                            rng.random_range(-scale..scale),
                        ));
                    }
                    probes.extend([(1e300, -1e300), (f64::MAX, 0.0), (1e12, 1e12)]);
                    for p in probes {
                        assert_eq!(path.nearest(p), scan_nearest(pts, p), "{a:?} {r:?} {p:?}");
                        looked += 1;
                    }
                    // A point that is not a place (positions are checked at the edge, so
                    // this is a guard) projects to no place along the path, without a panic.
                    for p in [(f64::NAN, 0.0), (f64::INFINITY, f64::NEG_INFINITY)] {
                        let (s, offset, _) = path.project(p);
                        assert!(!(s.is_finite() && offset.is_finite()), "{a:?} {r:?} {p:?}");
                    }
                }
            }
        }
        assert!(looked > 50_000);
    }

    #[test]
    fn a_clone_shares_its_points() {
        // Every session's safety corridor clones its junction's paths: a copy of each
        // path's points per session was 12 KiB of an idle session.
        let p = Path::new(&Layout::default(), Approach::South, Route::Left);
        let q = p.clone();
        assert_eq!(p, q);
        assert!(std::ptr::eq(p.points(), q.points()));
        let other = Path::new(&Layout::default(), Approach::South, Route::Left);
        assert!(!std::ptr::eq(p.points(), other.points()));
    }

    #[test]
    fn paths_start_at_the_stop_line_and_end_on_the_exit_road() {
        let layout = Layout::default();
        for a in Approach::ALL {
            for r in Route::ALL {
                let p = Path::new(&layout, a, r);
                let (x, y) = p.position(0.0);
                let (ox, oy) = layout.arm(a).out;
                assert!(
                    (x * ox + y * oy - layout.arm(a).stop_line).abs() < 1e-9,
                    "{a:?} {r:?}"
                );
                let (ex, ey) = p.position(p.end);
                let (xo, yo) = layout.arm(r.exit(a)).out;
                assert!(
                    ex * xo + ey * yo > layout.arm(r.exit(a)).crosswalk_band().1,
                    "{a:?} {r:?} ends on its exit road"
                );
                // Before the line, the path runs straight back up the approach.
                let (bx, by) = p.position(-10.0);
                assert!((bx * ox + by * oy - layout.arm(a).stop_line - 10.0).abs() < 1e-6);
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

#[cfg(test)]
mod junction_tests {
    use super::*;
    use crate::intersection::{ArmSpec, JunctionSpec, TrafficSide};
    use Approach::*;
    use Route::*;

    fn junction(arms: &[(Approach, f64)], traffic: TrafficSide) -> Layout {
        Layout::new(&JunctionSpec {
            traffic: Some(traffic),
            arms: Some(
                arms.iter()
                    .map(|&(a, h)| ArmSpec {
                        heading_deg: Some(h),
                        ..ArmSpec::new(a)
                    })
                    .collect(),
            ),
            map_frame: None,
        })
        .unwrap()
    }

    /// Every path of `layout` starts on its stop line, runs continuously (no gap between
    /// samples beyond a step and a bit) and ends beyond its exit crosswalk.
    fn paths_are_whole(layout: &Layout) {
        for a in Approach::ALL {
            for r in Route::ALL {
                if !layout.has_route(a, r) {
                    continue;
                }
                let p = Path::new(layout, a, r);
                let arm = layout.arm(a);
                assert!((arm.along(p.position(0.0)) - arm.stop_line).abs() < 1e-9);
                for w in p.points.windows(2) {
                    let gap = (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
                    assert!(gap < 2.0 * STEP, "{a:?} {r:?}: a gap of {gap}");
                }
                let exit = layout.arm(r.exit(a));
                assert!(exit.along(p.position(p.end)) > exit.crosswalk_band().1);
                assert!(
                    exit.across(p.position(p.end)) < 0.0,
                    "leaves on the outbound side"
                );
            }
        }
    }

    #[test]
    fn skewed_and_t_junction_paths_are_whole_and_conflict_as_expected() {
        let skewed = junction(
            &[(North, 100.0), (East, 20.0), (South, 280.0), (West, 200.0)],
            TrafficSide::Right,
        );
        paths_are_whole(&skewed);
        let t = ConflictTable::new(&skewed);
        assert!(t.conflict(North, Straight, East, Straight).is_some());
        assert!(t.conflict(North, Straight, South, Straight).is_none());
        assert!(t.conflict(South, Left, North, Straight).is_some());
        let tee = junction(
            &[(North, 90.0), (East, 0.0), (South, 270.0)],
            TrafficSide::Right,
        );
        paths_are_whole(&tee);
        let t = ConflictTable::new(&tee);
        // The stem's left turn crosses the through road's traffic from the right, and
        // nothing conflicts with a route into the missing arm.
        assert!(t.conflict(East, Left, North, Straight).is_some());
        assert!(t.conflict(East, Right, North, Straight).is_none());
        assert!(
            t.conflict(East, Right, South, Straight).is_some(),
            "they merge"
        );
        assert!(t.conflict(South, Left, North, Straight).is_none());
    }

    #[test]
    fn under_left_hand_traffic_the_right_turn_crosses_oncoming_traffic() {
        let l = junction(
            &[(North, 90.0), (East, 0.0), (South, 270.0), (West, 180.0)],
            TrafficSide::Left,
        );
        paths_are_whole(&l);
        let t = ConflictTable::new(&l);
        assert!(t.conflict(South, Right, North, Straight).is_some());
        assert!(t.conflict(South, Left, North, Straight).is_none());
        assert!(t.conflict(South, Left, North, Left).is_none());
        // A vehicle from the south keeps left: east of the axis is its lane.
        let p = Path::new(&l, South, Straight);
        assert!(p.position(-5.0).0 < 0.0, "{:?}", p.position(-5.0));
    }

    #[test]
    fn a_two_lane_arm_puts_turns_in_their_lanes() {
        let mut arms: Vec<ArmSpec> = Approach::ALL.iter().map(|&a| ArmSpec::new(a)).collect();
        arms[2].lanes_in = Some(2);
        arms[2].lanes_out = Some(2);
        let l = Layout::new(&JunctionSpec {
            arms: Some(arms),
            ..Default::default()
        })
        .unwrap();
        paths_are_whole(&l);
        let south = l.arm(South);
        let left = Path::new(&l, South, Left).position(-3.0);
        let right = Path::new(&l, South, Right).position(-3.0);
        assert!((south.across(left) - 1.75).abs() < 1e-9);
        assert!((south.across(right) - 5.25).abs() < 1e-9);
        // The wider road pushes the east and west arms' mouths out.
        assert!(l.arm(East).box_edge > 3.5 && l.arm(North).box_edge == 3.5);
    }
}
