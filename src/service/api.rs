//! The service's own request and response types. The core speaks these; the REST layer
//! serves them as JSON as they are, and the gRPC layer translates them to and from the
//! protobuf messages.

use crate::intersection::{Approach, Control, Intent, JunctionSpec, Route};
use crate::perception::SeenTracks;
use crate::pipeline::{Explanation, PlannerKind, SessionPipeline, StepResult};
use crate::planners::IntentMarginal;
use crate::pomdp::right_of_way::{RowAction, RowModel, VEHICLE_SLOTS};
use crate::safety::{SafetySettings, Threat, Veto};
use crate::sensors::EgoVehicle;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// What the service knows about the intersection and the driver's plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct IntersectionContext {
    /// How the intersection is controlled.
    pub control: Control,
    /// The approach the driver comes from.
    pub ego_approach: Approach,
    /// The route the driver intends.
    pub ego_route: Route,
    /// The ego's body and the point of it each frame's position gives (default: a
    /// 4.5 × 1.8 m car, positions at its body centre).
    #[serde(default)]
    pub ego_vehicle: EgoVehicle,
    /// The junction (default: the built-in one, four 1-lane arms at the compass points,
    /// right-hand traffic, positions in the junction frame).
    #[serde(default, skip_serializing_if = "is_builtin")]
    pub junction: JunctionSpec,
}

fn is_builtin(j: &JunctionSpec) -> bool {
    *j == JunctionSpec::default()
}

/// A `u64` written to JSON as a string and read from a string or a number.
mod u64_in_json {
    use serde::de::{self, Visitor};
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &u64, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(v)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
        struct Digits;
        impl Visitor<'_> for Digits {
            type Value = u64;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an integer from 0 to 18446744073709551615, as a string or a number")
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<u64, E> {
                Ok(v)
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<u64, E> {
                if v.is_empty() || !v.bytes().all(|b| b.is_ascii_digit()) {
                    return Err(E::invalid_value(de::Unexpected::Str(v), &self));
                }
                v.parse()
                    .map_err(|_| E::invalid_value(de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_any(Digits)
    }
}

/// What a session does with frames that come while one of its frames is being decided.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Backlog {
    /// Latest frame wins (the default): the newest waiting frame is decided and the older
    /// ones are skipped, never decided late; the next decision counts them in
    /// `frames_skipped`. On a `Drive` stream a skipped frame gets no answer; a skipped
    /// unary call (`Decide`, REST) gets `ABORTED` / 409 `aborted`.
    #[default]
    Latest,
    /// Every frame is decided, in arrival order, however late (replays and audits).
    Queue,
}

/// Planner settings of a session; a field left out takes the default (the paper's).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SessionSettings {
    /// Seed of every random stream of the session (default 0). In JSON a string of
    /// digits, as proto3's JSON mapping writes 64-bit integers (a JavaScript number holds
    /// 53 bits); a number is read as well.
    #[serde(default, with = "u64_in_json")]
    #[schema(value_type = String, pattern = "^[0-9]{1,20}$", example = "10834399201619998531")]
    pub seed: u64,
    /// Belief particles (default 500, at most 20 000).
    #[serde(default)]
    pub particles: Option<u32>,
    /// POMCP simulations or DESPOT trials per decision (defaults 150 and 100, at most
    /// 100 000).
    #[serde(default)]
    pub simulations: Option<u32>,
    /// Search depth (POMCP 6, DESPOT 4; at most 100).
    #[serde(default)]
    pub max_depth: Option<u32>,
    /// POMCP's UCB1 exploration constant (default 8).
    #[serde(default)]
    pub exploration: Option<f64>,
    /// DESPOT's scenario count K (default 32, at most 500).
    #[serde(default)]
    pub scenarios: Option<u32>,
    /// Time allowed per frame, milliseconds (default: the server's, 50).
    #[serde(default)]
    pub deadline_ms: Option<f64>,
    /// The safety check's margins and limits for this session (default: the server's;
    /// docs/SAFETY.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetySettings>,
    /// Frames that come while one is being decided: `latest` (default) or `queue`.
    #[serde(default)]
    pub backlog: Backlog,
    /// Record the session to an MCAP file (default off; the server needs `--record-dir`;
    /// docs/RECORDING.md).
    #[serde(default)]
    pub record: bool,
}

/// A request to open a session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateSession {
    /// The session's id, where the caller chooses it (32 lowercase hex digits, 128 random
    /// bits) so that a proxy can route its creation by it; the service picks one otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub session_id: Option<String>,
    /// The planner: fsm, qmdp, pomcp or despot.
    pub planner: PlannerKind,
    /// Its settings.
    #[serde(default)]
    pub settings: SessionSettings,
    /// The intersection.
    pub context: IntersectionContext,
}

/// The probability that a road user on an approach is there, and of each intent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RoadUserIntent {
    /// The approach.
    pub approach: Approach,
    /// Probability that someone is there.
    pub presence: f64,
    /// Probability of yielding to the driver.
    #[serde(rename = "yield")]
    pub yield_: f64,
    /// Probability of going straight through first.
    pub proceed: f64,
    /// Probability of turning across the driver's path first.
    pub turn_across: f64,
    /// The track id of the road user the frame shows there (absent where the belief holds
    /// one that the frame does not show).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<u64>,
}

impl RoadUserIntent {
    /// The most likely intent (ties to the lower class, as the planners break them).
    pub fn most_likely(&self) -> Option<Intent> {
        crate::planners::argmax([self.yield_, self.proceed, self.turn_across])
            .map(|k| Intent::ALL[k])
    }
}

/// A summary of a session's belief.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct BeliefSummary {
    /// Particles held.
    pub particles: u32,
    /// Effective sample size of their weights.
    pub effective_sample_size: f64,
    /// Probability that the road is slippery.
    pub slippery: f64,
    /// Presence and intent per other approach.
    pub road_users: Vec<RoadUserIntent>,
    /// The last action recommended.
    pub last_action: RowAction,
}

/// A session, as the service describes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionInfo {
    /// 128 random bits as 32 hex digits.
    pub session_id: String,
    /// The planner.
    pub planner: PlannerKind,
    /// The settings in force, defaults filled in.
    pub settings: SessionSettings,
    /// The intersection.
    pub context: IntersectionContext,
    /// Frames decided so far.
    pub frames: u64,
    /// Timestamp of the last frame decided, seconds.
    pub last_timestamp_s: Option<f64>,
    /// Seconds since the last frame or since creation.
    pub idle_s: f64,
    /// The belief (absent before the first frame).
    pub belief: Option<BeliefSummary>,
}

/// The value a planner gives an action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ActionValueOut {
    /// The action.
    pub action: RowAction,
    /// Its value, where the planner has one.
    pub value: Option<f64>,
    /// Visits or trials below the root.
    pub visits: u64,
}

/// Wall-clock time of each stage of a frame, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StageTimings {
    /// Validation.
    pub validate_ms: f64,
    /// Perception (objects to the observation).
    pub perception_ms: f64,
    /// Belief update.
    pub belief_ms: f64,
    /// Planning.
    pub plan_ms: f64,
    /// The whole frame, queueing included.
    pub total_ms: f64,
}

/// One decision.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DecisionOut {
    /// Which frame of the session it answers, from 0.
    pub frame_index: u64,
    /// The recommendation.
    pub action: RowAction,
    /// Confidence in [0, 1].
    pub confidence: f64,
    /// Per-action values.
    pub action_values: Vec<ActionValueOut>,
    /// The predicted intent of each road user the belief tracks.
    pub intents: Vec<RoadUserIntent>,
    /// Why, in words.
    pub reason: String,
    /// Set when the decision is a conservative fallback (never GO).
    pub degraded: bool,
    /// Time per stage.
    pub timings: StageTimings,
    /// Simulations or trials the planner ran.
    pub simulations: u64,
    /// Set when the safety check turned the planner's recommendation down.
    #[serde(default)]
    pub safety_override: bool,
    /// What the check found, when it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetyOverride>,
    /// Frames of the session skipped since the last decision, the newest having won
    /// (session setting `backlog`).
    #[serde(default)]
    pub frames_skipped: u64,
    /// What decided it: the rule, the road user by its track id, and the time gap.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub explanation: Option<Explanation>,
}

/// Why the safety check vetoed the planner: who can reach which conflict area of the ego's
/// path, and how soon.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SafetyOverride {
    /// What the planner recommended: GO, or a YIELD that would take the ego into the box.
    pub planner_action: RowAction,
    /// The road user's track id (absent for the phantom of an occluded approach).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<u64>,
    /// `vehicle`, `pedestrian` or `occluded approach`.
    pub road_user: String,
    /// The occluded approach, for a phantom.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach: Option<Approach>,
    /// The conflict area, in words (`east-straight path`, `north crosswalk`).
    pub conflict_area: String,
    /// Its earliest entry less the ego's exit from the area, seconds.
    pub time_gap_s: f64,
}

impl SafetyOverride {
    /// The answer's account of `veto`.
    pub fn of(veto: &Veto) -> Self {
        SafetyOverride {
            planner_action: veto.vetoed,
            track_id: veto.threat.track_id(),
            road_user: veto.threat.kind().to_string(),
            approach: match veto.threat {
                Threat::Phantom { approach } => Some(approach),
                _ => None,
            },
            conflict_area: veto.area.to_string(),
            time_gap_s: veto.gap_s,
        }
    }
}

/// A planner and its defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlannerInfo {
    /// The planner.
    pub planner: PlannerKind,
    /// What it is.
    pub description: String,
    /// Its default settings.
    pub defaults: SessionSettings,
}

/// The reply to closing a session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ClosedSession {
    /// The session.
    pub session_id: String,
    /// Frames it decided.
    pub frames: u64,
}

impl RoadUserIntent {
    /// The road user in slot `m.subject` of `model`, from the belief's intent marginal
    /// (`None` where the marginal is not over the three intents), with the track the frame
    /// showed there.
    pub fn of(model: &RowModel, m: &IntentMarginal, seen: &SeenTracks) -> Option<Self> {
        if m.subject >= VEHICLE_SLOTS || m.probabilities.len() != Intent::ALL.len() {
            return None;
        }
        Some(RoadUserIntent {
            approach: model.slot_approach(m.subject),
            presence: m.presence,
            yield_: m.probabilities[Intent::Yield as usize],
            proceed: m.probabilities[Intent::Proceed as usize],
            turn_across: m.probabilities[Intent::Turn as usize],
            track_id: seen.vehicles[m.subject],
        })
    }
}

impl BeliefSummary {
    /// The summary of `pipeline`'s belief (`None` before its first frame): one entry per
    /// other approach, with presence 0 where no particle has a road user there.
    pub fn of(pipeline: &SessionPipeline) -> Option<Self> {
        let filter = pipeline.belief()?;
        let particles = filter.particles();
        let model = pipeline.model();
        let seen = pipeline.seen_tracks();
        let marginals = pipeline.belief_intents();
        let road_users = (0..VEHICLE_SLOTS)
            .map(|k| {
                marginals
                    .iter()
                    .find(|m| m.subject == k)
                    .and_then(|m| RoadUserIntent::of(model, m, seen))
                    .unwrap_or(RoadUserIntent {
                        approach: model.slot_approach(k),
                        presence: 0.0,
                        yield_: 0.0,
                        proceed: 0.0,
                        turn_across: 0.0,
                        track_id: seen.vehicles[k],
                    })
            })
            .collect();
        let slippery: f64 = particles
            .states()
            .iter()
            .zip(particles.weights())
            .filter(|(s, _)| s.slippery)
            .map(|(_, w)| w)
            .sum();
        Some(BeliefSummary {
            particles: particles.states().len() as u32,
            effective_sample_size: particles.effective_sample_size(),
            slippery: slippery
                / particles
                    .weights()
                    .iter()
                    .sum::<f64>()
                    .max(f64::MIN_POSITIVE),
            road_users,
            last_action: pipeline.last_action(),
        })
    }
}

impl DecisionOut {
    /// The answer to frame `index` from a pipeline step: the planner's decision with its
    /// values, intents and reason, or the step's own fallback, flagged degraded.
    pub fn from_step(
        index: u64,
        pipeline: &SessionPipeline,
        step: &StepResult,
        timings: StageTimings,
    ) -> Self {
        match (&step.decision, &step.fallback) {
            (Some(d), None) => DecisionOut {
                frame_index: index,
                action: step.action,
                confidence: d.confidence,
                action_values: d
                    .action_values
                    .iter()
                    .map(|v| ActionValueOut {
                        action: v.action,
                        value: v.value,
                        visits: v.visits,
                    })
                    .collect(),
                intents: d
                    .intents
                    .iter()
                    .filter_map(|m| RoadUserIntent::of(pipeline.model(), m, &step.seen))
                    .collect(),
                reason: match &step.safety.veto {
                    Some(veto) => format!("{}: {veto}", pipeline.kind().title()),
                    None => format!(
                        "{} recommends {} with confidence {:.2}: {}",
                        pipeline.kind().title(),
                        d.action.label(),
                        d.confidence,
                        step.explanation.text
                    ),
                },
                degraded: false,
                timings,
                simulations: d.stats.simulations,
                safety_override: step.safety.veto.is_some(),
                safety: step.safety.veto.as_ref().map(SafetyOverride::of),
                frames_skipped: 0,
                explanation: Some(step.explanation.clone()),
            },
            (_, fallback) => DecisionOut::fallback(
                index,
                step.action,
                fallback
                    .as_ref()
                    .map_or_else(String::new, |f| f.to_string()),
                timings,
            ),
        }
    }

    /// A conservative answer to frame `index` (never GO), flagged degraded, with
    /// confidence 0 and the reason it is one.
    pub fn fallback(index: u64, action: RowAction, reason: String, timings: StageTimings) -> Self {
        DecisionOut {
            frame_index: index,
            action,
            confidence: 0.0,
            action_values: Vec::new(),
            intents: Vec::new(),
            reason: reason.clone(),
            degraded: true,
            timings,
            simulations: 0,
            safety_override: false,
            safety: None,
            frames_skipped: 0,
            explanation: Some(Explanation::fallback(reason)),
        }
    }
}
