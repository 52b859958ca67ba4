//! The physical safety check under every planner: before the ego is told GO, can any road
//! user reach a conflict area of the ego's path while the ego occupies it?
//!
//! Whatever the planner's belief, a GO is vetoed (made YIELD, or STOP where a pedestrian is
//! the reason or the ego is past its line) when a road user that is tested could enter a
//! conflict area before the ego, on its GO profile, has left it plus a margin. The test is
//! kinematic: footprints, velocities, bounded acceleration, and a road user that can still
//! stop is taken to be able to wait. Who is tested follows Autoware's intersection module:
//!
//! * anyone already in a conflict area, and anyone who cannot stop before it;
//! * vehicles with priority over the ego under the rule set (an arrival before the ego's,
//!   a priority road, the vehicle on the right), unless one has stood still at its line for
//!   [`SafetyLimits::patience_s`] while the ego waits too: it is waving the ego through
//!   ([`SafetyLimits::wave_by_place`] reads standing by place and keeps the wave while
//!   the ego moves off on it);
//! * vehicles whose compliance the belief cannot rule out, and vehicles at their line that
//!   are moving off;
//! * pedestrians on the road at, or stepping towards, the ego's crosswalks, and those
//!   standing at their kerbs until they have let the ego wait; a crosswalk is judged for
//!   as long as the ego can stop short of its far edge, even once the ego is committed to
//!   the areas it shares with traffic;
//! * a phantom vehicle at the speed limit on every approach that cannot be seen, at the
//!   edge of what was last seen clear, where it would have priority.
//!
//! `corridor.rs` builds the conflict areas once per session, `kinematics.rs` the timing,
//! `scene.rs` what the check sees, and `check.rs` the check and its memory.

mod check;
mod corridor;
mod kinematics;
mod scene;

pub use check::{SafetyCheck, SafetyVerdict, TestedGap};
pub use corridor::{ConflictArea, CrosswalkArea, EgoCorridor};
pub use kinematics::{GoProfile, time_to_cover};
pub use scene::{RoadUser, SafetyScene};

use crate::intersection::{Approach, PATIENCE_S, Route, WireName};
use crate::pomdp::right_of_way::RowAction;
use serde::{Deserialize, Serialize};

/// The safety check's margins and the limits it assumes of road users (docs/SAFETY.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyLimits {
    /// Whether the check runs (off only for research: `rowguard suite --no-safety`).
    pub enabled: bool,
    /// Seconds before the ego enters an area that another must have left it. Default 0.5.
    pub entry_margin_s: f64,
    /// Seconds after the ego has left an area before another may reach it. Default 1.0.
    pub exit_margin_s: f64,
    /// Seconds before the driver acts on GO. Default 0.5.
    pub reaction_s: f64,
    /// The ego's acceleration on GO, m/s². Default 2.0.
    pub ego_accel: f64,
    /// The ego's top speed through the junction on GO, m/s. Default 10.
    pub ego_speed: f64,
    /// The ego's top speed when turning, m/s. Default 5.
    pub ego_turn_speed: f64,
    /// The ego's hardest braking, m/s²: past the distance it needs, it is committed and
    /// not vetoed. Default 6.
    pub ego_max_brake: f64,
    /// The braking the driver uses to take a GO back at the next decision, m/s²: a GO
    /// after which the ego could still stop so before the first area is not vetoed yet.
    /// Default 3.
    pub ego_brake: f64,
    /// The acceleration other vehicles are allowed, m/s². Default 1.5.
    pub other_accel: f64,
    /// The braking a yielding driver is allowed, m/s²: one who would need more cannot
    /// stop, and is tested. Default 4.
    pub other_brake: f64,
    /// The speed limit: others accelerate up to it, phantoms drive at it, m/s. Default
    /// 13.9 (50 km/h).
    pub speed_limit: f64,
    /// A pedestrian's top speed (running), m/s. Default 2.5.
    pub pedestrian_speed: f64,
    /// A pedestrian's acceleration, m/s². Default 1.5.
    pub pedestrian_accel: f64,
    /// Clearance between bodies, metres. Default 0.3.
    pub lateral_margin_m: f64,
    /// A vehicle whose probability of ignoring the right of way, in the belief, is above
    /// this is tested whatever the rules say. Default 0.2.
    pub runner_threshold: f64,
    /// How far up an approach the sensors see when it is not occluded, metres. Default 50.
    pub visibility_m: f64,
    /// A vehicle with priority that has stood at its line this long while the ego waits
    /// too, or a pedestrian at the kerb of one of the ego's crosswalks, is taken to be
    /// letting the ego go, seconds. Default 3.
    pub patience_s: f64,
    /// Research, off by default (`rowguard suite --wave-by-place`): a priority holder
    /// stands while it stays within 1.5 m of where it came to rest, whatever its tracked
    /// speed, its wave holds while the ego moves off on it, and a vehicle with priority
    /// moving off its line vetoes even a GO the next decision could take back
    /// (docs/RESULTS.md, "Holding a place, and taking the wave").
    pub wave_by_place: bool,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        SafetyLimits {
            enabled: true,
            entry_margin_s: 0.5,
            exit_margin_s: 1.0,
            reaction_s: 0.5,
            ego_accel: 2.0,
            ego_speed: 10.0,
            ego_turn_speed: 5.0,
            ego_max_brake: 6.0,
            ego_brake: 3.0,
            other_accel: 1.5,
            other_brake: 4.0,
            speed_limit: 13.9,
            pedestrian_speed: 2.5,
            pedestrian_accel: 1.5,
            lateral_margin_m: 0.3,
            runner_threshold: 0.2,
            visibility_m: 50.0,
            patience_s: PATIENCE_S,
            wave_by_place: false,
        }
    }
}

/// A number of the limits outside its range: the field and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {value} is not a finite number in [{min}, {max}]")]
pub struct SafetyLimitError {
    /// The field, as `safety.<name>`.
    pub field: String,
    /// What it was.
    pub value: f64,
    /// The least allowed.
    pub min: f64,
    /// The most allowed.
    pub max: f64,
}

impl SafetyLimitError {
    /// `Ok` when `value` is finite and within `[min, max]`, else the error naming `field`.
    fn check(
        field: std::fmt::Arguments<'_>,
        value: f64,
        min: f64,
        max: f64,
    ) -> Result<(), SafetyLimitError> {
        if value.is_finite() && value >= min && value <= max {
            return Ok(());
        }
        Err(SafetyLimitError {
            field: field.to_string(),
            value,
            min,
            max,
        })
    }
}

/// Why [`SafetyLimits::set`] refused a setting.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SafetySetError {
    /// No numeric field has this name.
    #[error("no safety limit is named {name:?} (the limits: {})", SafetyLimits::field_names().join(", "))]
    Unknown {
        /// The name given.
        name: String,
    },
    /// The value is outside the field's range.
    #[error(transparent)]
    OutOfRange(SafetyLimitError),
}

impl SafetyLimits {
    /// The numeric fields by name, each with its range: the one list behind
    /// [`Self::validate`] and [`Self::set`].
    fn fields_mut(&mut self) -> [(&'static str, &mut f64, f64, f64); 17] {
        [
            ("entry_margin_s", &mut self.entry_margin_s, 0.0, 10.0),
            ("exit_margin_s", &mut self.exit_margin_s, 0.0, 10.0),
            ("reaction_s", &mut self.reaction_s, 0.0, 5.0),
            ("ego_accel", &mut self.ego_accel, 0.3, 10.0),
            ("ego_speed", &mut self.ego_speed, 1.0, 40.0),
            ("ego_turn_speed", &mut self.ego_turn_speed, 1.0, 40.0),
            ("ego_max_brake", &mut self.ego_max_brake, 1.0, 12.0),
            ("ego_brake", &mut self.ego_brake, 0.5, 12.0),
            ("other_accel", &mut self.other_accel, 0.1, 10.0),
            ("other_brake", &mut self.other_brake, 1.0, 12.0),
            ("speed_limit", &mut self.speed_limit, 1.0, 70.0),
            ("pedestrian_speed", &mut self.pedestrian_speed, 0.5, 10.0),
            ("pedestrian_accel", &mut self.pedestrian_accel, 0.1, 10.0),
            ("lateral_margin_m", &mut self.lateral_margin_m, 0.0, 3.0),
            ("runner_threshold", &mut self.runner_threshold, 0.0, 1.0),
            ("visibility_m", &mut self.visibility_m, 0.0, 500.0),
            ("patience_s", &mut self.patience_s, 0.5, 60.0),
        ]
    }

    /// The names of the numeric fields, in the order of the table in docs/SAFETY.md.
    pub fn field_names() -> Vec<&'static str> {
        SafetyLimits::default()
            .fields_mut()
            .into_iter()
            .map(|(name, ..)| name)
            .collect()
    }

    /// Sets the numeric field `name` to `value` (a research sweep's way in), refusing an
    /// unknown name or a value outside the field's range.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), SafetySetError> {
        let Some((_, field, min, max)) = self.fields_mut().into_iter().find(|(n, ..)| *n == name)
        else {
            return Err(SafetySetError::Unknown {
                name: name.to_string(),
            });
        };
        SafetyLimitError::check(format_args!("safety.{name}"), value, min, max)
            .map_err(SafetySetError::OutOfRange)?;
        *field = value;
        Ok(())
    }

    /// Checks every number; the error names the first out of range as `prefix.<field>`.
    pub fn validate(&self, prefix: &str) -> Result<(), SafetyLimitError> {
        for (name, value, min, max) in self.clone().fields_mut() {
            SafetyLimitError::check(format_args!("{prefix}.{name}"), *value, min, max)?;
        }
        Ok(())
    }
}

/// What a session may change of the check, per field (unset: the server's setting).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SafetySettings {
    /// Seconds before the ego enters an area that another must have left it.
    #[serde(default)]
    pub entry_margin_s: Option<f64>,
    /// Seconds after the ego has left an area before another may reach it.
    #[serde(default)]
    pub exit_margin_s: Option<f64>,
    /// Seconds before the driver acts on GO.
    #[serde(default)]
    pub reaction_s: Option<f64>,
    /// The ego's acceleration on GO, m/s².
    #[serde(default)]
    pub ego_accel: Option<f64>,
    /// The speed limit others accelerate up to and phantoms drive at, m/s.
    #[serde(default)]
    pub speed_limit: Option<f64>,
    /// Belief probability of ignoring the right of way above which a vehicle is tested.
    #[serde(default)]
    pub runner_threshold: Option<f64>,
}

impl SafetySettings {
    /// `base` with these fields applied.
    pub fn apply(&self, base: &SafetyLimits) -> SafetyLimits {
        SafetyLimits {
            entry_margin_s: self.entry_margin_s.unwrap_or(base.entry_margin_s),
            exit_margin_s: self.exit_margin_s.unwrap_or(base.exit_margin_s),
            reaction_s: self.reaction_s.unwrap_or(base.reaction_s),
            ego_accel: self.ego_accel.unwrap_or(base.ego_accel),
            speed_limit: self.speed_limit.unwrap_or(base.speed_limit),
            runner_threshold: self.runner_threshold.unwrap_or(base.runner_threshold),
            ..base.clone()
        }
    }
}

/// Who made the check veto.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Threat {
    /// A tracked vehicle or cyclist.
    Vehicle {
        /// Its track id.
        track_id: u64,
    },
    /// A tracked pedestrian (or someone the stack could not classify, on a crosswalk).
    Pedestrian {
        /// Its track id.
        track_id: u64,
    },
    /// The phantom vehicle of an approach that cannot be seen.
    Phantom {
        /// The approach.
        approach: Approach,
    },
}

impl Threat {
    /// The track id of a tracked road user.
    pub fn track_id(&self) -> Option<u64> {
        match self {
            Threat::Vehicle { track_id } | Threat::Pedestrian { track_id } => Some(*track_id),
            Threat::Phantom { .. } => None,
        }
    }

    /// Its kind, in words (for metrics and tables).
    pub fn kind(&self) -> &'static str {
        match self {
            Threat::Vehicle { .. } => "vehicle",
            Threat::Pedestrian { .. } => "pedestrian",
            Threat::Phantom { .. } => "occluded approach",
        }
    }
}

/// Which conflict area of the ego's path.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "area")]
pub enum AreaName {
    /// Where the path of traffic from `approach` along `route` meets the ego's.
    Path {
        /// Its approach.
        approach: Approach,
        /// Its route.
        route: Route,
    },
    /// The crosswalk across `road`.
    Crosswalk {
        /// The road.
        road: Approach,
    },
}

impl std::fmt::Display for AreaName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AreaName::Path { approach, route } => {
                write!(f, "{}-{} path", approach.wire_name(), route.wire_name())
            }
            AreaName::Crosswalk { road } => write!(f, "{} crosswalk", road.wire_name()),
        }
    }
}

/// A GO the check turned down.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Veto {
    /// What the planner recommended: GO, or a YIELD that would take the ego into the box.
    pub vetoed: RowAction,
    /// What the ego is told instead: YIELD, or STOP.
    pub action: RowAction,
    /// Who can reach the area.
    pub threat: Threat,
    /// Where.
    pub area: AreaName,
    /// Its earliest entry less the ego's exit from the area, seconds (negative: it can be
    /// there while the ego is).
    pub gap_s: f64,
}

impl std::fmt::Display for Veto {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let who = match self.threat {
            Threat::Vehicle { track_id } => format!("vehicle {track_id}"),
            Threat::Pedestrian { track_id } => format!("pedestrian {track_id}"),
            Threat::Phantom { approach } => {
                format!("an unseen vehicle on the {} approach", approach.wire_name())
            }
        };
        write!(
            f,
            "safety override: {} vetoed, {who} can reach the {} with a time gap of {:+.1} s to the ego's exit; {}",
            self.vetoed.label(),
            self.area,
            self.gap_s,
            self.action.label()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every numeric limit can be set by its name, to exactly the value and nothing else,
    /// and each name's range is the one `validate` checks.
    #[test]
    fn each_limit_is_set_by_its_name_within_its_range() {
        let names = SafetyLimits::field_names();
        assert_eq!(names.len(), 17);
        for name in &names {
            let mut limits = SafetyLimits::default();
            let (min, max) = limits
                .clone()
                .fields_mut()
                .into_iter()
                .find(|(n, ..)| n == name)
                .map(|(_, _, lo, hi)| (lo, hi))
                .expect("a named field");
            let value = (min + max) / 2.0;
            limits.set(name, value).expect("inside the range");
            assert!(limits.validate("t").is_ok(), "{name}");
            let changed: Vec<&str> = limits
                .clone()
                .fields_mut()
                .into_iter()
                .zip(SafetyLimits::default().fields_mut())
                .filter(|((_, a, ..), (_, b, ..))| **a != **b)
                .map(|((n, ..), _)| n)
                .collect();
            assert!(
                changed.is_empty() || changed == [*name],
                "{name}: {changed:?}"
            );
            assert!(
                limits
                    .fields_mut()
                    .iter()
                    .any(|(n, v, ..)| n == name && **v == value)
            );
            for bad in [min - 1.0, max + 1.0, f64::NAN, f64::INFINITY] {
                let before = limits.clone();
                let e = limits.set(name, bad).expect_err("outside the range");
                assert!(e.to_string().contains(&format!("safety.{name}")), "{e}");
                assert_eq!(limits, before, "a refused value changes nothing");
            }
        }
        let e = SafetyLimits::default().set("exit_margin", 1.0).unwrap_err();
        assert!(
            e.to_string().contains("exit_margin_s"),
            "names the limits: {e}"
        );
    }

    #[test]
    fn the_limits_are_checked_and_a_bad_one_is_named() {
        assert!(SafetyLimits::default().validate("core.safety").is_ok());
        let bad = SafetyLimits {
            exit_margin_s: f64::NAN,
            ..SafetyLimits::default()
        };
        let e = bad.validate("core.safety").unwrap_err();
        assert_eq!(e.field, "core.safety.exit_margin_s");
        assert!(e.to_string().contains("core.safety.exit_margin_s"), "{e}");
        let patched = SafetySettings {
            speed_limit: Some(1e6),
            ..SafetySettings::default()
        }
        .apply(&SafetyLimits::default());
        assert_eq!(
            patched.validate("settings.safety").unwrap_err().field,
            "settings.safety.speed_limit"
        );
    }

    #[test]
    fn the_limits_read_from_toml_with_defaults_and_no_unknown_keys() {
        let l: SafetyLimits = toml::from_str("exit_margin_s = 2.0\npatience_s = 5.0").unwrap();
        assert_eq!((l.exit_margin_s, l.patience_s), (2.0, 5.0));
        assert_eq!(l.entry_margin_s, SafetyLimits::default().entry_margin_s);
        let e = toml::from_str::<SafetyLimits>("exit_margin = 2.0").unwrap_err();
        assert!(e.to_string().contains("exit_margin"), "{e}");
    }
}
