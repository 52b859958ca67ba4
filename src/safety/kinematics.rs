//! Bounded-acceleration kinematics: how soon a road user can cover a distance, and the
//! ego's GO profile through its corridor.

/// The least time, seconds, to cover `distance` metres from speed `v0` (negative: moving
/// away, so it must first stop and turn), accelerating at `accel` up to `max_speed` (a
/// road user already faster holds its speed). Infinite where it cannot get there.
pub fn time_to_cover(distance: f64, v0: f64, accel: f64, max_speed: f64) -> f64 {
    if distance <= 0.0 {
        return 0.0;
    }
    let (mut t, mut d, mut v) = (0.0, distance, v0);
    if v < 0.0 {
        if accel <= 0.0 {
            return f64::INFINITY;
        }
        t += -v / accel;
        d += v * v / (2.0 * accel);
        v = 0.0;
    }
    let top = max_speed.max(v);
    if accel <= 0.0 || v >= top {
        return if v > 0.0 { t + d / v } else { f64::INFINITY };
    }
    let ramp = (top * top - v * v) / (2.0 * accel);
    if d <= ramp {
        t + (-v + (v * v + 2.0 * accel * d).sqrt()) / accel
    } else {
        t + (top - v) / accel + (d - ramp) / top
    }
}

/// The ego on GO: from its speed now, accelerating at `accel` up to `top_speed`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoProfile {
    /// Speed now, m/s.
    pub speed: f64,
    /// Acceleration on GO, m/s².
    pub accel: f64,
    /// Speed it does not exceed, m/s.
    pub top_speed: f64,
    /// Seconds before the driver acts on GO.
    pub reaction: f64,
}

impl GoProfile {
    /// The earliest time its front reaches `distance` metres ahead: acting at once.
    pub fn earliest(&self, distance: f64) -> f64 {
        time_to_cover(distance, self.speed, self.accel, self.top_speed)
    }

    /// How far it has gone and how fast it goes `seconds` after GO, acting at once.
    pub fn after(&self, seconds: f64) -> (f64, f64) {
        let top = self.top_speed.max(self.speed);
        let ramp = if self.accel > 0.0 {
            ((top - self.speed) / self.accel).max(0.0)
        } else {
            0.0
        };
        if seconds <= ramp {
            let v = self.speed + self.accel * seconds;
            ((self.speed + v) / 2.0 * seconds, v)
        } else {
            let d = (self.speed + top) / 2.0 * ramp + top * (seconds - ramp);
            (d, top)
        }
    }

    /// The time it has covered `distance` metres, acting after the reaction time (the
    /// later reading, for when it leaves an area).
    pub fn latest(&self, distance: f64) -> f64 {
        if distance <= 0.0 {
            return 0.0;
        }
        self.reaction + time_to_cover(distance, self.speed, self.accel, self.top_speed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covering_a_distance_under_bounded_acceleration() {
        // From rest at 2 m/s² with no speed cap reached: d = a t² / 2.
        assert!((time_to_cover(16.0, 0.0, 2.0, 100.0) - 4.0).abs() < 1e-9);
        // Already at the cap: constant speed.
        assert!((time_to_cover(20.0, 10.0, 2.0, 10.0) - 2.0).abs() < 1e-9);
        // Faster than the cap: it holds its own speed.
        assert!((time_to_cover(30.0, 15.0, 2.0, 10.0) - 2.0).abs() < 1e-9);
        // Ramp to the cap, then cruise: 0 → 4 m/s in 2 s over 4 m, then 6 m at 4 m/s.
        assert!((time_to_cover(10.0, 0.0, 2.0, 4.0) - 3.5).abs() < 1e-9);
        // Walking away at 1 m/s: 0.5 s to stop (0.25 m further), then 2.25 m from rest.
        assert!((time_to_cover(2.0, -1.0, 2.0, 100.0) - 2.0).abs() < 1e-9);
        // Nothing to cover; and no way to get there.
        assert_eq!(time_to_cover(-1.0, 0.0, 1.0, 1.0), 0.0);
        assert!(time_to_cover(5.0, 0.0, 0.0, 10.0).is_infinite());
    }

    #[test]
    fn the_go_profile_leaves_later_than_it_arrives() {
        let go = GoProfile {
            speed: 0.0,
            accel: 2.0,
            top_speed: 10.0,
            reaction: 0.5,
        };
        assert!((go.earliest(16.0) - 4.0).abs() < 1e-9);
        assert!((go.latest(16.0) - 4.5).abs() < 1e-9);
    }
}
