//! `rowguard fusion-report`: the paper's RQ1 and RQ2 measured on the synthetic sensors.
//!
//! Each scenario is run with the oracle driving the ego (so every estimator sees the same
//! world), and at every decision interval the rig renders camera boxes and lidar.
//!
//! * **RQ1** (state estimation): camera-only (each box's monocular ground-plane estimate),
//!   lidar-only (ground-grid clusters) and fused (frustum) detections are matched to the
//!   true objects within 60 m (Hungarian on distance, 5 m gate) and their position error
//!   taken; each also feeds its own tracker, whose confirmed tracks updated this frame and
//!   at least once before (so that their velocity is observed) give position and velocity
//!   errors and the NEES of the 4-state estimate against the truth.
//! * **RQ2** (interpretation): the observation the sensors path builds (fusion, tracking,
//!   perception) against the noise-free observation of the true state, beside the
//!   object-list and ideal paths with the paper's noise: vehicle presence, arrival order,
//!   pedestrian presence, occlusion flags and route cues.

use super::closed_loop::{ClosedLoop, DecisionRecord};
use super::suite::{PerceptionPath, SuiteConfig, scenario_model};
use crate::fusion::{Detection, FusedFrame, MultiObjectTracker, SensorFusion, TrackerConfig};
use crate::intersection::ConflictTable;
use crate::perception::ObjectPerception;
use crate::pomdp::right_of_way::{
    CrosswalkView, NoiseConfig, Order, RowAction, RowModel, RowObservation, VEHICLE_SLOTS,
    VehicleView,
};
use crate::rng::child_rng;
use crate::sensors::{Frame, ObjectList};
use crate::sim::scenario::Scenario;
use crate::sim::sensors::{
    IdealPerception, IdealPerceptionConfig, RenderTruth, SyntheticObjectStack, SyntheticSensorRig,
};
use nalgebra::{Vector2, Vector4};
use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Arc;

/// Objects farther than this from the ego are not scored, metres.
const SCORED_RANGE: f64 = 60.0;
/// Estimates farther than this from any true object are unmatched, metres.
const MATCH_GATE: f64 = 5.0;
/// The two-sided 95 % band of χ² with 4 degrees of freedom.
const NEES_BAND: (f64, f64) = (0.4844, 11.1433);

/// Accumulated errors of one estimator.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EstimatorErrors {
    /// Matched detections.
    pub detections: usize,
    /// Root mean square position error of the matched detections, metres.
    pub detection_position_rmse: f64,
    /// Share of the true objects in range that a detection matched.
    pub detection_recall: f64,
    /// Matched confirmed track states.
    pub tracks: usize,
    /// Root mean square track position error, metres.
    pub track_position_rmse: f64,
    /// Root mean square track velocity error, m/s.
    pub track_velocity_rmse: f64,
    /// Mean NEES of the track states (4 for a consistent filter).
    pub mean_nees: f64,
    /// Share of track states whose NEES lies inside the two-sided 95 % χ²(4) band.
    pub nees_in_band: f64,
    #[serde(skip)]
    sums: [f64; 6],
    #[serde(skip)]
    truth_in_range: usize,
}

impl EstimatorErrors {
    fn finish(&mut self) {
        let [det_sq, pos_sq, vel_sq, nees, in_band, _] = self.sums;
        let d = self.detections.max(1) as f64;
        let t = self.tracks.max(1) as f64;
        self.detection_position_rmse = (det_sq / d).sqrt();
        self.detection_recall = self.detections as f64 / self.truth_in_range.max(1) as f64;
        self.track_position_rmse = (pos_sq / t).sqrt();
        self.track_velocity_rmse = (vel_sq / t).sqrt();
        self.mean_nees = nees / t;
        self.nees_in_band = in_band / t;
    }
}

/// Agreement counts of one observation field.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Agreement {
    /// Cases compared.
    pub cases: usize,
    /// Cases that agreed.
    pub agreed: usize,
}

impl Agreement {
    fn add(&mut self, agreed: bool) {
        self.cases += 1;
        self.agreed += agreed as usize;
    }

    /// The share that agreed (`None` without cases).
    pub fn accuracy(&self) -> Option<f64> {
        (self.cases > 0).then(|| self.agreed as f64 / self.cases as f64)
    }
}

/// RQ2 for one perception path.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PathAgreement {
    /// Per approach slot: seen versus absent.
    pub vehicle_presence: Agreement,
    /// Where both see a vehicle that has arrived: the order against the ego's arrival.
    pub arrival_order: Agreement,
    /// Per crosswalk not reported occluded: occupied or clear.
    pub pedestrian_presence: Agreement,
    /// Per approach and crosswalk: reported occluded against hidden.
    pub occlusion: Agreement,
    /// Where both see a vehicle: its turn cue against its route.
    pub route_cue: Agreement,
}

/// The whole report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FusionReport {
    /// The suite's seed.
    pub seed: String,
    /// Scenarios run.
    pub scenarios: usize,
    /// Frames rendered.
    pub frames: usize,
    /// RQ1: camera only.
    pub camera: EstimatorErrors,
    /// RQ1: lidar only.
    pub lidar: EstimatorErrors,
    /// RQ1: fused.
    pub fused: EstimatorErrors,
    /// RQ1: camera only against fused, on the objects both found.
    pub camera_vs_fused: HeadToHead,
    /// RQ1: lidar only against fused, on the objects both found.
    pub lidar_vs_fused: HeadToHead,
    /// RQ2: the sensors path.
    pub sensors: PathAgreement,
    /// RQ2: the object-list path.
    pub objects: PathAgreement,
    /// RQ2: the ideal path.
    pub ideal: PathAgreement,
}

/// Optimal one-to-one matching of `a` to `b` by distance, pairs within `gate` only.
pub fn match_points(a: &[Vector2<f64>], b: &[Vector2<f64>], gate: f64) -> Vec<(usize, usize)> {
    let n = a.len().max(b.len());
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let far = (gate * 1000.0).round() as i64 + 1;
    let mut costs = vec![far; n * n];
    for (i, p) in a.iter().enumerate() {
        for (j, q) in b.iter().enumerate() {
            let d = (p - q).norm();
            if d <= gate {
                costs[i * n + j] = (d * 1000.0).round() as i64;
            }
        }
    }
    let Ok(m) = Matrix::from_vec(n, n, costs.clone()) else {
        return Vec::new();
    };
    let (_, cols) = kuhn_munkres_min(&m);
    cols.into_iter()
        .enumerate()
        .filter(|(i, j)| *i < a.len() && *j < b.len() && costs[i * n + j] < far)
        .collect()
}

struct Estimator {
    errors: EstimatorErrors,
    tracker: MultiObjectTracker,
}

/// Errors of one estimator in one frame, by true object.
#[derive(Default)]
struct FrameErrors {
    /// Squared detection position error.
    detections: BTreeMap<usize, f64>,
    /// Squared track position and velocity errors.
    tracks: BTreeMap<usize, (f64, f64)>,
}

impl Estimator {
    fn score(
        &mut self,
        t: f64,
        detections: &[Detection],
        truth: &[(Vector2<f64>, Vector4<f64>)],
    ) -> FrameErrors {
        let mut frame = FrameErrors::default();
        let e = &mut self.errors;
        e.truth_in_range += truth.len();
        let truth_pos: Vec<Vector2<f64>> = truth.iter().map(|(p, _)| *p).collect();
        let det_pos: Vec<Vector2<f64>> = detections.iter().map(|d| d.position).collect();
        for (i, j) in match_points(&det_pos, &truth_pos, MATCH_GATE) {
            let sq = (det_pos[i] - truth_pos[j]).norm_squared();
            e.detections += 1;
            e.sums[0] += sq;
            frame.detections.insert(j, sq);
        }
        self.tracker.step(t, detections);
        let tracks: Vec<_> = self
            .tracker
            .confirmed()
            .filter(|tr| !tr.coasting() && tr.hits >= 2)
            .collect();
        let track_pos: Vec<Vector2<f64>> = tracks.iter().map(|tr| tr.filter.position()).collect();
        for (i, j) in match_points(&track_pos, &truth_pos, MATCH_GATE) {
            let f = &tracks[i].filter;
            let truth_state = truth[j].1;
            let pos = (f.position() - truth_pos[j]).norm_squared();
            let vel = (f.velocity() - Vector2::new(truth_state.z, truth_state.w)).norm_squared();
            e.tracks += 1;
            e.sums[1] += pos;
            e.sums[2] += vel;
            frame.tracks.insert(j, (pos, vel));
            if let Some(nees) = f.nees(&truth_state) {
                e.sums[3] += nees;
                e.sums[4] += (NEES_BAND.0..=NEES_BAND.1).contains(&nees) as u8 as f64;
            }
        }
        frame
    }
}

/// One estimator against the fused one on the objects both found.
#[derive(Clone, Debug, Default, Serialize)]
pub struct HeadToHead {
    /// Detections of the same objects compared.
    pub detections: usize,
    /// Detection position RMSE alone and fused, metres.
    pub detection_position_rmse: (f64, f64),
    /// Track states of the same objects compared.
    pub tracks: usize,
    /// Track position RMSE alone and fused, metres.
    pub track_position_rmse: (f64, f64),
    /// Track velocity RMSE alone and fused, m/s.
    pub track_velocity_rmse: (f64, f64),
    #[serde(skip)]
    sums: [f64; 6],
}

impl HeadToHead {
    fn add(&mut self, alone: &FrameErrors, fused: &FrameErrors) {
        for (j, a) in &alone.detections {
            if let Some(f) = fused.detections.get(j) {
                self.detections += 1;
                self.sums[0] += a;
                self.sums[1] += f;
            }
        }
        for (j, a) in &alone.tracks {
            if let Some(f) = fused.tracks.get(j) {
                self.tracks += 1;
                self.sums[2] += a.0;
                self.sums[3] += f.0;
                self.sums[4] += a.1;
                self.sums[5] += f.1;
            }
        }
    }

    fn finish(&mut self) {
        let (d, t) = (self.detections.max(1) as f64, self.tracks.max(1) as f64);
        let r = |x: f64, n: f64| (x / n).sqrt();
        self.detection_position_rmse = (r(self.sums[0], d), r(self.sums[1], d));
        self.track_position_rmse = (r(self.sums[2], t), r(self.sums[3], t));
        self.track_velocity_rmse = (r(self.sums[4], t), r(self.sums[5], t));
    }
}

fn zero_noise() -> IdealPerceptionConfig {
    IdealPerceptionConfig {
        position_sigma: 0.0,
        noise: NoiseConfig {
            dropout: 0.0,
            occlusion: 0.0,
            zone_correct: 1.0,
            zone_adjacent: 0.0,
            motion_correct: 1.0,
            cue_correct: 1.0,
            runner_cue_correct: 1.0,
            order_correct: 1.0,
            braking_correct: 1.0,
            braking_elsewhere: 0.0,
            miss: 0.0,
            far_miss: 0.0,
            false_positive: 0.0,
            pedestrian_miss: 0.0,
            road_hint_correct: 1.0,
        },
        ..IdealPerceptionConfig::default()
    }
}

/// Compares one observation with the truth; `occluded` gives, per slot and crosswalk, the
/// reported and the true occlusion where the path reports it.
fn compare(
    out: &mut PathAgreement,
    obs: &RowObservation,
    truth: &RowObservation,
    occlusion: Option<(&[bool; 5], &[bool; 5])>,
) {
    if obs.dropout {
        return;
    }
    for (o, t) in obs.vehicles.iter().zip(truth.vehicles.iter()) {
        let seen = matches!(o, VehicleView::Seen { .. });
        let present = matches!(t, VehicleView::Seen { .. });
        if !matches!(o, VehicleView::Occluded) {
            out.vehicle_presence.add(seen == present);
        }
        if let (
            VehicleView::Seen {
                order: oo, cue: oc, ..
            },
            VehicleView::Seen {
                order: to, cue: tc, ..
            },
        ) = (o, t)
        {
            if *to != Order::Unknown || *oo != Order::Unknown {
                out.arrival_order.add(oo == to);
            }
            out.route_cue.add(oc == tc);
        }
    }
    for (o, t) in obs.crosswalks.iter().zip(truth.crosswalks.iter()) {
        if *o != CrosswalkView::Occluded {
            out.pedestrian_presence
                .add((*o == CrosswalkView::Occupied) == (*t == CrosswalkView::Occupied));
        }
    }
    if let Some((reported, hidden)) = occlusion {
        for k in 0..5 {
            out.occlusion.add(reported[k] == hidden[k]);
        }
    }
}

/// What the report runs over one scenario: an estimator per RQ1 source, the session's
/// fusion, and the perception stages of the sensors and object-list paths (RQ2).
struct ScenarioProbe {
    model: RowModel,
    camera: Estimator,
    lidar: Estimator,
    fused: Estimator,
    fusion: SensorFusion,
    sensor_perception: ObjectPerception,
    object_perception: ObjectPerception,
}

impl ScenarioProbe {
    fn new(model: RowModel, config: &SuiteConfig) -> Self {
        let estimator = |track_monocular: bool| Estimator {
            errors: EstimatorErrors::default(),
            tracker: MultiObjectTracker::new(TrackerConfig {
                track_monocular,
                ..config.session.fusion.tracker.clone()
            }),
        };
        let (layout, step) = (model.layout().clone(), model.config.step_seconds);
        ScenarioProbe {
            camera: estimator(true),
            lidar: estimator(false),
            fused: estimator(false),
            fusion: SensorFusion::new(&layout, config.session.fusion.clone()),
            sensor_perception: ObjectPerception::new(&layout, step),
            object_perception: ObjectPerception::new(&layout, step),
            model,
        }
    }

    /// RQ1 on one frame: each source's detections scored against the true objects in
    /// range, and fed to its tracker; returns the session fusion's own detections.
    fn estimate(
        &mut self,
        report: &mut FusionReport,
        frame: &Frame,
        truth: &RenderTruth,
    ) -> FusedFrame {
        let t = frame.timestamp_s;
        let ego = Vector2::new(frame.ego.x, frame.ego.y);
        let in_range: Vec<(Vector2<f64>, Vector4<f64>)> = truth
            .objects
            .iter()
            .map(|o| (Vector2::new(o.x, o.y), Vector4::new(o.x, o.y, o.vx, o.vy)))
            .filter(|(p, _)| (p - ego).norm() <= SCORED_RANGE)
            .collect();
        let scan = self.fusion.scan(frame);
        let fuser = self.fusion.fuser();
        let fused = self.fusion.detect_scan(&scan);
        let c = self
            .camera
            .score(t, &fuser.camera_only(&scan.pose, &scan.views), &in_range);
        let l = self
            .lidar
            .score(t, &fuser.lidar_only(&scan.pose, &scan.points), &in_range);
        let f = self.fused.score(t, &fused.detections, &in_range);
        report.camera_vs_fused.add(&c, &f);
        report.lidar_vs_fused.add(&l, &f);
        fused
    }

    /// RQ2 on one frame: the sensors path's observation (from `list`, the session's
    /// fusion) against the noise-free one, with the occlusion flags it reported.
    fn interpret(
        &mut self,
        report: &mut FusionReport,
        frame: &Frame,
        list: Option<&ObjectList>,
        truth: &RenderTruth,
        truth_obs: &RowObservation,
    ) {
        let model = &self.model;
        let sensed =
            self.sensor_perception
                .observe_list(frame.timestamp_s, &frame.ego, list, model);
        let Some(list) = list else {
            return;
        };
        let road = |k: usize| {
            if k < VEHICLE_SLOTS {
                model.slot_approach(k)
            } else if k == VEHICLE_SLOTS {
                model.context.ego_approach
            } else {
                model.context.ego_route.exit(model.context.ego_approach)
            }
        };
        let mut reported = [false; 5];
        let mut hidden = [false; 5];
        for k in 0..5 {
            let (r, h) = if k < VEHICLE_SLOTS {
                (&list.occluded_approaches, &truth.occluded_approaches)
            } else {
                (&list.occluded_crosswalks, &truth.occluded_crosswalks)
            };
            reported[k] = r.contains(&road(k));
            hidden[k] = h.contains(&road(k));
        }
        compare(
            &mut report.sensors,
            &sensed,
            truth_obs,
            Some((&reported, &hidden)),
        );
    }

    /// Adds this scenario's RQ1 errors to the report's totals.
    fn add_errors(self, report: &mut FusionReport) {
        for (total, e) in [
            (&mut report.camera, self.camera.errors),
            (&mut report.lidar, self.lidar.errors),
            (&mut report.fused, self.fused.errors),
        ] {
            total.detections += e.detections;
            total.tracks += e.tracks;
            total.truth_in_range += e.truth_in_range;
            for k in 0..6 {
                total.sums[k] += e.sums[k];
            }
        }
    }
}

/// Runs the report over `scenarios`.
pub fn run(seed: &str, scenarios: &[Scenario], config: &SuiteConfig) -> FusionReport {
    let mut report = FusionReport {
        seed: seed.to_string(),
        scenarios: scenarios.len(),
        ..FusionReport::default()
    };
    let conflicts = Arc::new(ConflictTable::new(&config.sim.layout));
    let config = SuiteConfig {
        perception_path: PerceptionPath::Sensors,
        ..config.clone()
    };
    let rig = SyntheticSensorRig::new(config.sensors.clone());
    let stack = SyntheticObjectStack::new(config.objects.clone());
    let ideal = IdealPerception::new(config.perception.clone());
    let exact = IdealPerception::new(zero_noise());
    for scenario in scenarios {
        let model = scenario_model(scenario, &config.session.model, conflicts.clone());
        let mut probe = ScenarioProbe::new(model, &config);
        let mut world = ClosedLoop::new(scenario, &config);
        let mut rngs = (1..=4)
            .map(|k| child_rng(scenario.seed, 100 + k))
            .collect::<Vec<_>>();
        while world.next_decision() {
            let w = world.world();
            let (frame, truth) = rig.render_with_truth(w, &mut rngs[0]);
            report.frames += 1;
            let list = if truth.dropout {
                for e in [&mut probe.camera, &mut probe.lidar, &mut probe.fused] {
                    e.tracker.coast(w.time);
                }
                probe.fusion.observe(&frame)
            } else {
                let fused = probe.estimate(&mut report, &frame, &truth);
                probe.fusion.track(&frame, fused)
            };
            let truth_obs = exact.observe(w, &probe.model, &mut rngs[1]);
            probe.interpret(&mut report, &frame, list.as_ref(), &truth, &truth_obs);
            let object_frame = stack.render(w, &mut rngs[2]);
            let listed = probe.object_perception.observe(&object_frame, &probe.model);
            compare(&mut report.objects, &listed, &truth_obs, None);
            let noisy = ideal.observe(w, &probe.model, &mut rngs[3]);
            compare(&mut report.ideal, &noisy, &truth_obs, None);
            let action = world.label().map_or(RowAction::Go, |l| l.action);
            world.apply(DecisionRecord::acted(action), &|_| None);
        }
        probe.add_errors(&mut report);
    }
    for e in [&mut report.camera, &mut report.lidar, &mut report.fused] {
        e.finish();
    }
    report.camera_vs_fused.finish();
    report.lidar_vs_fused.finish();
    report
}

fn pct(a: &Agreement) -> String {
    a.accuracy().map_or("–".into(), |x| {
        format!("{:.1} % ({})", 100.0 * x, a.cases)
    })
}

/// The two tables as Markdown.
pub fn tables_markdown(r: &FusionReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "RQ1: state estimation ({} scenarios, seed {}, {} frames)\n",
        r.scenarios, r.seed, r.frames
    );
    let _ = writeln!(
        s,
        "| Estimator | Detections matched | Recall | Detection pos. RMSE (m) | Track pos. RMSE (m) | Track vel. RMSE (m/s) | Mean NEES (4) | NEES in 95 % band |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for (name, e) in [
        ("camera only", &r.camera),
        ("lidar only", &r.lidar),
        ("fused", &r.fused),
    ] {
        let _ = writeln!(
            s,
            "| {name} | {} | {:.1} % | {:.3} | {:.3} | {:.3} | {:.2} | {:.1} % |",
            e.detections,
            100.0 * e.detection_recall,
            e.detection_position_rmse,
            e.track_position_rmse,
            e.track_velocity_rmse,
            e.mean_nees,
            100.0 * e.nees_in_band
        );
    }
    let _ = writeln!(
        s,
        "\nRQ1: each sensor alone against the fused estimate, on the same objects\n"
    );
    let _ = writeln!(
        s,
        "| Alone | Detections | Detection pos. RMSE alone / fused (m) | Tracks | Track pos. RMSE alone / fused (m) | Track vel. RMSE alone / fused (m/s) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for (name, h) in [
        ("camera only", &r.camera_vs_fused),
        ("lidar only", &r.lidar_vs_fused),
    ] {
        let _ = writeln!(
            s,
            "| {name} | {} | {:.3} / {:.3} | {} | {:.3} / {:.3} | {:.3} / {:.3} |",
            h.detections,
            h.detection_position_rmse.0,
            h.detection_position_rmse.1,
            h.tracks,
            h.track_position_rmse.0,
            h.track_position_rmse.1,
            h.track_velocity_rmse.0,
            h.track_velocity_rmse.1
        );
    }
    let _ = writeln!(
        s,
        "\nRQ2: interpretation against the true state (agreement, cases)\n"
    );
    let _ = writeln!(
        s,
        "| Field | sensors (fused) | objects (paper noise) | ideal (paper noise) |"
    );
    let _ = writeln!(s, "|---|---|---|---|");
    type Field = fn(&PathAgreement) -> &Agreement;
    let rows: [(&str, Field); 5] = [
        ("vehicle presence", |p| &p.vehicle_presence),
        ("arrival order", |p| &p.arrival_order),
        ("pedestrian presence", |p| &p.pedestrian_presence),
        ("occlusion flags", |p| &p.occlusion),
        ("route cues", |p| &p.route_cue),
    ];
    for (name, field) in rows {
        let given = |p: &PathAgreement| {
            if name == "occlusion flags" {
                "given".to_string()
            } else {
                pct(field(p))
            }
        };
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} |",
            pct(field(&r.sensors)),
            given(&r.objects),
            given(&r.ideal)
        );
    }
    s
}
