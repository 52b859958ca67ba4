//! A constant-velocity Kalman filter on the ground plane: the state of one track.
//!
//! State `[x, y, vx, vy]` in the intersection frame; process noise is white acceleration
//! (σ per axis), measurements are positions with their own covariance.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};

/// The estimate of one object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConstantVelocityKalman {
    /// `[x, y, vx, vy]`.
    pub state: Vector4<f64>,
    /// Its covariance.
    pub covariance: Matrix4<f64>,
}

fn measurement() -> Matrix2x4<f64> {
    Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
}

/// What one position update left.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Innovation {
    /// The squared Mahalanobis distance of the measurement before the update.
    pub distance_squared: f64,
}

impl ConstantVelocityKalman {
    /// A filter at `position` with covariance `position_cov`, at rest with velocity
    /// standard deviation `velocity_sigma` per axis.
    pub fn new(position: Vector2<f64>, position_cov: Matrix2<f64>, velocity_sigma: f64) -> Self {
        let mut covariance = Matrix4::zeros();
        covariance
            .fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&position_cov);
        covariance[(2, 2)] = velocity_sigma.powi(2);
        covariance[(3, 3)] = velocity_sigma.powi(2);
        ConstantVelocityKalman {
            state: Vector4::new(position.x, position.y, 0.0, 0.0),
            covariance,
        }
    }

    /// The position.
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.state.x, self.state.y)
    }

    /// The velocity.
    pub fn velocity(&self) -> Vector2<f64> {
        Vector2::new(self.state.z, self.state.w)
    }

    /// The position's covariance.
    pub fn position_covariance(&self) -> Matrix2<f64> {
        self.covariance.fixed_view::<2, 2>(0, 0).into_owned()
    }

    /// Moves the estimate `dt` seconds on, with acceleration noise `accel_sigma` m/s².
    pub fn predict(&mut self, dt: f64, accel_sigma: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt;
        f[(1, 3)] = dt;
        let q = accel_sigma.powi(2);
        let (dt2, dt3, dt4) = (dt * dt, dt * dt * dt, dt * dt * dt * dt);
        let mut noise = Matrix4::zeros();
        for axis in 0..2 {
            let (p, v) = (axis, axis + 2);
            noise[(p, p)] = dt4 / 4.0 * q;
            noise[(p, v)] = dt3 / 2.0 * q;
            noise[(v, p)] = dt3 / 2.0 * q;
            noise[(v, v)] = dt2 * q;
        }
        self.state = f * self.state;
        self.covariance = f * self.covariance * f.transpose() + noise;
    }

    /// The innovation covariance of a position measurement with covariance `r`.
    pub fn innovation_covariance(&self, r: &Matrix2<f64>) -> Matrix2<f64> {
        self.position_covariance() + r
    }

    /// The squared Mahalanobis distance of a measurement (`None` if the innovation
    /// covariance is singular).
    pub fn distance_squared(&self, z: &Vector2<f64>, r: &Matrix2<f64>) -> Option<f64> {
        let s = self.innovation_covariance(r).try_inverse()?;
        let y = z - self.position();
        Some((y.transpose() * s * y)[(0, 0)])
    }

    /// Folds in a position measurement `z` with covariance `r` (Joseph form, so the
    /// covariance stays symmetric and positive semi-definite).
    pub fn update(&mut self, z: &Vector2<f64>, r: &Matrix2<f64>) -> Option<Innovation> {
        let h = measurement();
        let s = self.innovation_covariance(r);
        let s_inv = s.try_inverse()?;
        let y = z - self.position();
        let d2 = (y.transpose() * s_inv * y)[(0, 0)];
        let k = self.covariance * h.transpose() * s_inv;
        self.state += k * y;
        let i_kh = Matrix4::identity() - k * h;
        self.covariance = i_kh * self.covariance * i_kh.transpose() + k * r * k.transpose();
        self.covariance = (self.covariance + self.covariance.transpose()) / 2.0;
        Some(Innovation {
            distance_squared: d2,
        })
    }

    /// The normalised estimation error squared against a true state (`None` if the
    /// covariance is singular): χ² with 4 degrees of freedom when the filter is consistent.
    pub fn nees(&self, truth: &Vector4<f64>) -> Option<f64> {
        let e = self.state - truth;
        let p = self.covariance.try_inverse()?;
        Some((e.transpose() * p * e)[(0, 0)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_moving_target_is_followed_and_its_velocity_learned() {
        let mut kf = ConstantVelocityKalman::new(Vector2::zeros(), Matrix2::identity(), 5.0);
        let r = Matrix2::identity() * 0.01;
        for k in 1..=10 {
            kf.predict(1.0, 0.5);
            kf.update(&Vector2::new(3.0 * k as f64, 0.0), &r).unwrap();
        }
        assert!((kf.velocity().x - 3.0).abs() < 0.1, "{}", kf.velocity());
        assert!((kf.position().x - 30.0).abs() < 0.1);
        // Coasting grows the covariance.
        let before = kf.position_covariance().trace();
        kf.predict(1.0, 0.5);
        assert!(kf.position_covariance().trace() > before);
        assert!((kf.position().x - 33.0).abs() < 0.2);
    }
}
