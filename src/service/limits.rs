//! The per-session frame-rate limit: a token bucket that every frame of a session draws
//! from, whichever transport or stream it comes by.

use std::time::Instant;

/// A token bucket: `rate_hz` tokens a second, at most `burst` held. A rate of zero turns
/// the limit off.
#[derive(Debug)]
pub struct FrameRateLimit {
    rate_hz: f64,
    burst: f64,
    tokens: f64,
    refilled: Instant,
}

impl FrameRateLimit {
    /// A full bucket.
    pub fn new(rate_hz: f64, burst: u32) -> Self {
        let burst = f64::from(burst.max(1));
        FrameRateLimit {
            rate_hz: if rate_hz.is_finite() {
                rate_hz.max(0.0)
            } else {
                0.0
            },
            burst,
            tokens: burst,
            refilled: Instant::now(),
        }
    }

    /// Takes one token at `now`; `Err(wait)` when there is none, with the seconds until
    /// one is due.
    pub fn take(&mut self, now: Instant) -> Result<(), f64> {
        if self.rate_hz == 0.0 {
            return Ok(());
        }
        let elapsed = now.saturating_duration_since(self.refilled).as_secs_f64();
        self.tokens = (self.tokens + elapsed * self.rate_hz).min(self.burst);
        self.refilled = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            Ok(())
        } else {
            Err((1.0 - self.tokens) / self.rate_hz)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_burst_is_allowed_then_the_rate() {
        let t0 = Instant::now();
        let mut b = FrameRateLimit::new(10.0, 3);
        for _ in 0..3 {
            assert!(b.take(t0).is_ok());
        }
        let wait = b.take(t0).unwrap_err();
        assert!((wait - 0.1).abs() < 1e-9, "{wait}");
        // 0.25 s later two tokens have come back, not more.
        let t1 = t0 + Duration::from_millis(250);
        assert!(b.take(t1).is_ok());
        assert!(b.take(t1).is_ok());
        assert!(b.take(t1).is_err());
        // Idle for an hour refills to the burst only.
        let t2 = t1 + Duration::from_secs(3600);
        for _ in 0..3 {
            assert!(b.take(t2).is_ok());
        }
        assert!(b.take(t2).is_err());
    }

    #[test]
    fn zero_or_nonsense_rates_turn_the_limit_off() {
        for rate in [0.0, f64::NAN, -5.0] {
            let mut b = FrameRateLimit::new(rate, 1);
            let t = Instant::now();
            assert!((0..1000).all(|_| b.take(t).is_ok()), "{rate}");
        }
    }
}
