//! The ego's corridor: its path through the junction and the conflict areas on it, where
//! another road user's path, or a crosswalk, crosses or joins it.

use crate::intersection::{Approach, ConflictTable, Layout, Path, Route, STEP};

/// Half the width of the widest road user the areas allow for (a bus), metres.
pub const WIDEST_HALF_WIDTH: f64 = 1.3;

/// A conflict area runs at most this far along either path, metres: beyond it two paths
/// that merge into one lane are a queue, not a crossing.
pub const MERGE_SPAN: f64 = 12.0;

/// Where the ego's path and another's come close enough for their bodies to touch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConflictArea {
    /// The other path: its approach and route.
    pub approach: Approach,
    /// Its route.
    pub route: Route,
    /// `[start, end]` arc lengths on the ego's path.
    pub ego: (f64, f64),
    /// `[start, end]` arc lengths on the other path.
    pub other: (f64, f64),
}

/// A crosswalk the ego's path crosses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrosswalkArea {
    /// The road it crosses.
    pub road: Approach,
    /// Whether it is the ego's entry crosswalk (else its exit).
    pub entry: bool,
    /// `[start, end]` arc lengths on the ego's path.
    pub ego: (f64, f64),
    /// The ego path's position across the arm there, metres (positive towards the inbound
    /// lanes).
    pub across: f64,
}

impl CrosswalkArea {
    /// Whether the ego, stopping at arc length `reachable` at the latest, can still stop
    /// short of someone on it: before its far edge, since a pedestrian crosses the ego's
    /// path anywhere between its edges (an ego standing with its front on a crosswalk
    /// still waits for whoever walks in front of it).
    pub fn ahead_of(&self, reachable: f64) -> bool {
        self.ego.1 > reachable
    }
}

/// The ego's path and every conflict area on it.
#[derive(Clone, Debug)]
pub struct EgoCorridor {
    /// The ego's path.
    pub path: Path,
    /// Areas shared with other approaches' paths.
    pub areas: Vec<ConflictArea>,
    /// The crosswalks on it.
    pub crosswalks: Vec<CrosswalkArea>,
    /// Every path of the other approaches the layout has, for placing road users.
    pub others: Vec<Path>,
}

impl EgoCorridor {
    /// The corridor of an ego of width `ego_width` from `approach` along `route`, with
    /// `lateral_margin` metres of clearance between bodies.
    pub fn new(
        table: &ConflictTable,
        approach: Approach,
        route: Route,
        ego_width: f64,
        lateral_margin: f64,
    ) -> Self {
        let layout = table.layout();
        let path = table.path(approach, route).clone();
        let reach = ego_width / 2.0 + WIDEST_HALF_WIDTH + lateral_margin;
        let others: Vec<Path> = Approach::ALL
            .iter()
            .filter(|&&a| a != approach)
            .flat_map(|&a| Route::ALL.iter().map(move |&r| (a, r)))
            .filter(|&(a, r)| layout.has_route(a, r))
            .map(|(a, r)| table.path(a, r).clone())
            .collect();
        let areas = others
            .iter()
            .filter_map(|other| area_between(&path, other, reach))
            .collect();
        EgoCorridor {
            crosswalks: crosswalks_on(layout, &path),
            path,
            areas,
            others,
        }
    }

    /// Whether the ego, stopping at arc length `reachable` at the latest, can still stop
    /// short of someone on one of its crosswalks.
    pub fn crosswalk_ahead(&self, reachable: f64) -> bool {
        self.crosswalks.iter().any(|c| c.ahead_of(reachable))
    }

    /// The nearest start of an area on the ego's path beyond arc length `s`: of any area,
    /// or (`crosswalks` false) of one shared with traffic. Infinite if none is.
    pub fn first_start_after(&self, s: f64, crosswalks: bool) -> f64 {
        let walks = self.crosswalks.iter().filter(|_| crosswalks);
        self.areas
            .iter()
            .map(|a| a.ego.0)
            .chain(walks.map(|c| c.ego.0))
            .filter(|&start| start > s)
            .fold(f64::INFINITY, f64::min)
    }
}

/// The stretch of `ego` and `other` within `reach` of each other, from a little before
/// the box on, capped at [`MERGE_SPAN`] along each.
fn area_between(ego: &Path, other: &Path, reach: f64) -> Option<ConflictArea> {
    let from = |p: &Path| ((p.box_entry - 3.0).max(0.0) / STEP) as usize;
    let (mut e, mut o) = ((f64::INFINITY, f64::NEG_INFINITY), (f64::INFINITY, 0.0f64));
    let mut o_end = f64::NEG_INFINITY;
    let reach2 = reach * reach;
    for (i, pa) in ego.points().iter().enumerate().skip(from(ego)) {
        for (j, pb) in other.points().iter().enumerate().skip(from(other)) {
            if (pa.0 - pb.0).powi(2) + (pa.1 - pb.1).powi(2) < reach2 {
                let (si, sj) = (i as f64 * STEP, j as f64 * STEP);
                e = (e.0.min(si), e.1.max(si));
                o.0 = o.0.min(sj);
                o_end = o_end.max(sj);
            }
        }
    }
    if !e.0.is_finite() {
        return None;
    }
    o.1 = o_end;
    Some(ConflictArea {
        approach: other.from,
        route: other.route,
        ego: (e.0, e.1.min(e.0 + MERGE_SPAN)),
        other: (o.0, o.1.min(o.0 + MERGE_SPAN)),
    })
}

/// The crosswalks `path` crosses: its entry road's and its exit road's, where they have
/// one.
fn crosswalks_on(layout: &Layout, path: &Path) -> Vec<CrosswalkArea> {
    let exit = path.route.exit(path.from);
    [(path.from, true), (exit, false)]
        .into_iter()
        .filter(|(road, _)| layout.arm(*road).crosswalk.is_some())
        .filter_map(|(road, entry)| {
            let span = path.crosswalk_span(road)?;
            let mid = path.position((span.0 + span.1) / 2.0);
            Some(CrosswalkArea {
                road,
                entry,
                ego: span,
                across: layout.arm(road).across(mid),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_ego_crosses_both_side_roads_and_not_the_opposite_one() {
        let table = ConflictTable::new(&Layout::default());
        let c = EgoCorridor::new(&table, Approach::South, Route::Straight, 1.8, 0.3);
        let with = |a: Approach, r: Route| c.areas.iter().find(|x| x.approach == a && x.route == r);
        assert!(with(Approach::East, Route::Straight).is_some());
        assert!(with(Approach::West, Route::Straight).is_some());
        assert!(with(Approach::North, Route::Straight).is_none());
        // A left turn from the north crosses the ego's path; a right turn from the north
        // stays on the far side.
        assert!(with(Approach::North, Route::Left).is_some());
        assert!(with(Approach::North, Route::Right).is_none());
        for a in &c.areas {
            assert!(a.ego.0 <= a.ego.1 && a.ego.1 - a.ego.0 <= MERGE_SPAN);
            assert!(a.other.0 <= a.other.1 && a.other.1 - a.other.0 <= MERGE_SPAN);
            assert!(a.ego.0 > 0.0, "areas lie past the stop line: {a:?}");
        }
        // Entry and exit crosswalks, the entry first along the path.
        assert_eq!(c.crosswalks.len(), 2);
        assert!(c.crosswalks[0].entry && c.crosswalks[0].ego.1 < c.crosswalks[1].ego.0);
        assert!(c.first_start_after(f64::NEG_INFINITY, true) <= c.crosswalks[0].ego.0);
        assert!(c.first_start_after(f64::NEG_INFINITY, false) > c.crosswalks[0].ego.0);
    }
}
