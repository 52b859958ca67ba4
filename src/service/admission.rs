//! Admission by load: how much of their deadline the service's recent frames used, as an
//! average that fades when frames stop, so that new sessions are refused while the open
//! ones are near their deadlines (docs/API.md "Backlog", "At capacity").

use std::sync::Mutex;
use std::time::Instant;

/// The weight of the newest frame in the average.
const WEIGHT: f64 = 0.1;
/// Without frames the average halves every this many seconds.
const HALF_LIFE_S: f64 = 1.0;
/// The most a frame counts for: a missed deadline, whose search was cut short.
const MOST: f64 = 2.0;

/// A decaying average of the share of its deadline each frame took, queueing included.
#[derive(Debug)]
pub struct LoadGauge {
    state: Mutex<(f64, Instant)>,
}

impl Default for LoadGauge {
    fn default() -> Self {
        LoadGauge {
            state: Mutex::new((0.0, Instant::now())),
        }
    }
}

fn faded(level: f64, since: Instant, now: Instant) -> f64 {
    level * 0.5f64.powf(now.saturating_duration_since(since).as_secs_f64() / HALF_LIFE_S)
}

impl LoadGauge {
    /// Counts a frame answered after `share` of its deadline (1 or more: it missed).
    pub fn record(&self, share: f64) {
        let share = if share.is_finite() {
            share.clamp(0.0, MOST)
        } else {
            MOST
        };
        let now = Instant::now();
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let level = faded(state.0, state.1, now);
        *state = (level + WEIGHT * (share - level), now);
    }

    /// The average now: recent frames' share of their deadline, faded by the time since
    /// the last one.
    pub fn level(&self) -> f64 {
        let state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        faded(state.0, state.1, Instant::now())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_level_follows_the_frames_and_fades_without_them() {
        let g = LoadGauge::default();
        assert_eq!(g.level(), 0.0);
        for _ in 0..40 {
            g.record(1.0);
        }
        assert!(g.level() > 0.9, "{}", g.level());
        for _ in 0..40 {
            g.record(0.1);
        }
        assert!(g.level() < 0.2, "{}", g.level());
        g.record(f64::NAN);
        assert!(g.level() <= MOST);
        let state = *g.state.lock().unwrap();
        assert!(
            faded(
                state.0,
                state.1,
                state.1 + std::time::Duration::from_secs(3)
            ) < state.0 / 7.0
        );
    }
}
