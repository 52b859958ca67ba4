//! Drivers who are not the planners' model: profiles drawn per vehicle for the stress
//! suite. Each profile changes how one simulated driver follows, accepts gaps and keeps
//! the rules; the paper's driver is [`DriverProfile::default`], and the paper's suites
//! draw nothing else.

use crate::rng::SimRng;
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// How a driver breaks (or keeps) the rules at the line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Behaviour {
    /// Keeps the rules, as the paper's drivers do.
    #[default]
    Compliant,
    /// Brakes late and stops past the line, on the crosswalk or at the box's edge.
    LateBraker {
        /// How far past the line it comes to rest, metres.
        overshoot_m: f64,
    },
    /// Rolls forward while waiting its turn, then stops again (it never reverses).
    Creeper {
        /// How far past the line it rolls, metres.
        creep_m: f64,
    },
    /// Goes out of turn once it has waited this long at its line.
    Impatient {
        /// Seconds it waits before going whatever the rules say.
        patience_s: f64,
    },
}

/// One simulated driver's profile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriverProfile {
    /// Time headway it keeps behind the vehicle ahead, seconds (paper: 1.2).
    pub headway_s: f64,
    /// Seconds between being free to go and moving off from a stop (paper: 0).
    pub reaction_s: f64,
    /// A conflicting vehicle expected at its line further ahead than this, seconds, does
    /// not stop it from going: its critical gap (paper: 4).
    pub critical_gap_s: f64,
    /// How it keeps the rules.
    pub behaviour: Behaviour,
}

impl Default for DriverProfile {
    fn default() -> Self {
        DriverProfile {
            headway_s: 1.2,
            reaction_s: 0.0,
            critical_gap_s: super::rules::ORDER_HORIZON,
            behaviour: Behaviour::Compliant,
        }
    }
}

impl DriverProfile {
    /// Whether it is the paper's driver.
    pub fn is_paper(&self) -> bool {
        *self == DriverProfile::default()
    }

    /// A profile drawn for the stress suite: headway 0.8–2 s, reaction 0.3–1.5 s, critical
    /// gap 3–7 s, and behaviour: 15 % late brakers (0.5–3 m past the line), 10 % creepers
    /// (0.5–2 m), 15 % impatient (after 3–8 s), the rest compliant.
    pub fn draw(rng: &mut SimRng) -> Self {
        let u: f64 = rng.random();
        let behaviour = if u < 0.15 {
            Behaviour::LateBraker {
                overshoot_m: rng.random_range(0.5..3.0),
            }
        } else if u < 0.25 {
            Behaviour::Creeper {
                creep_m: rng.random_range(0.5..2.0),
            }
        } else if u < 0.4 {
            Behaviour::Impatient {
                patience_s: rng.random_range(3.0..8.0),
            }
        } else {
            Behaviour::Compliant
        };
        DriverProfile {
            headway_s: rng.random_range(0.8..2.0),
            reaction_s: rng.random_range(0.3..1.5),
            critical_gap_s: rng.random_range(3.0..7.0),
            behaviour,
        }
    }

    /// The gap before the line at which it comes to rest, metres (negative: past it).
    pub fn stop_short(&self, paper: f64) -> f64 {
        match self.behaviour {
            Behaviour::LateBraker { overshoot_m } => -overshoot_m,
            _ => paper,
        }
    }
}
