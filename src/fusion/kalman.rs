//! The paper's Kalman filter (section 3), on a linear filter core that can take more states.
//!
//! State and measurement are z = x = [vL, vR, theta-dot] (mm/s, mm/s, rad/s). Propagation is equations 8 and 9 with
//! the paper's Phi (the wheel speeds persist, the yaw rate is what equation 6 makes of them); the update is
//! equations 10 to 12 with H = I.
//!
//! Conditioning: equation 12, (I - K) P, equals the Joseph form (I - K) P (I - K)^T + K R K^T only for the exact
//! optimal gain, and in floating point it loses symmetry and can lose positive definiteness when R is tiny next to P
//! (the gyro's 1e-6 against the wheels' 0.8). We use the Joseph form and then symmetrise, which keeps P symmetric
//! positive definite for any gain; the innovation covariance P + R is factorised by Cholesky and an update whose
//! S is not positive definite is refused, not applied.
//!
//! The core is generic in the number of states `N` and measurements `M` so the paper's model can grow the states the
//! next step needs (beta and gyro bias, observed through a non-identity H).

use nalgebra::{SMatrix, SVector};

/// Index of the left wheel speed in the state.
pub const V_LEFT: usize = 0;
/// Index of the right wheel speed in the state.
pub const V_RIGHT: usize = 1;
/// Index of the yaw rate in the state.
pub const YAW_RATE: usize = 2;

/// The innovation covariance was not positive definite: the update was not applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("innovation covariance is not positive definite; update skipped")]
pub struct NotPositiveDefinite;

/// A linear Kalman filter: state estimate and its covariance.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearKalman<const N: usize> {
    pub x: SVector<f64, N>,
    pub p: SMatrix<f64, N, N>,
}

impl<const N: usize> LinearKalman<N> {
    pub fn new(x: SVector<f64, N>, p: SMatrix<f64, N, N>) -> Self {
        LinearKalman { x, p }
    }

    /// Equations 8 and 9: x = Phi x, P = Phi P Phi^T + Q.
    pub fn propagate(&mut self, phi: &SMatrix<f64, N, N>, q: &SMatrix<f64, N, N>) {
        self.x = phi * self.x;
        self.p = symmetrised(phi * self.p * phi.transpose() + q);
    }

    /// Equations 10 to 12 for a measurement z = H x + noise(R), with the Joseph-form covariance update.
    /// Returns the residual r = z - H x (equation 7) on success.
    pub fn update<const M: usize>(
        &mut self,
        z: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
    ) -> Result<SVector<f64, M>, NotPositiveDefinite> {
        let residual = z - h * self.x;
        let s = h * self.p * h.transpose() + r;
        let chol = s.cholesky().ok_or(NotPositiveDefinite)?;
        // K = P H^T S^-1, computed as (S^-1 H P)^T since S and P are symmetric.
        let k: SMatrix<f64, N, M> = chol.solve(&(h * self.p)).transpose();
        self.x += k * residual;
        let i_kh = SMatrix::<f64, N, N>::identity() - k * h;
        self.p = symmetrised(i_kh * self.p * i_kh.transpose() + k * r * k.transpose());
        Ok(residual)
    }
}

fn symmetrised<const N: usize>(m: SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (m + m.transpose()) * 0.5
}

/// The paper's three-state model: Phi from beta * l, H = I, Q and R diagonal.
#[derive(Clone, Debug, PartialEq)]
pub struct PaperModel {
    pub phi: SMatrix<f64, 3, 3>,
    pub h: SMatrix<f64, 3, 3>,
    /// Q for one reference step.
    pub q: SMatrix<f64, 3, 3>,
    pub r: SMatrix<f64, 3, 3>,
}

impl PaperModel {
    /// `beta_l_mm` is beta times the axle length in mm; `q` and `r` are the diagonals (see `KalmanConfig`).
    pub fn new(beta_l_mm: f64, q: [f64; 3], r: [f64; 3]) -> Self {
        PaperModel {
            phi: Self::phi(beta_l_mm),
            h: SMatrix::identity(),
            q: SMatrix::from_diagonal(&SVector::from(q)),
            r: SMatrix::from_diagonal(&SVector::from(r)),
        }
    }

    /// The paper's Phi: rows [1 0 0], [0 1 0], [-1/(beta l), 1/(beta l), 0].
    pub fn phi(beta_l_mm: f64) -> SMatrix<f64, 3, 3> {
        let g = 1.0 / beta_l_mm;
        SMatrix::<f64, 3, 3>::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -g, g, 0.0)
    }

    /// One step of the paper's filter: propagate with the wheel speeds' entries of Q scaled by `wheel_q_scale`
    /// (the step's length over the reference step), then update with z.
    ///
    /// Only the wheel speeds persist from step to step (Phi's identity block), so only their process noise is a
    /// random walk whose variance grows with the step's length. The yaw rate has no memory in Phi: each step
    /// predicts it afresh from the wheel speeds by equation 6, and Q's yaw-rate entry is the variance of that
    /// prediction's error at any instant (skid-steer slip, beta's residual), which a shorter step does not shrink.
    /// Scaled down with the step, it would tell the filter that the wheels predict the yaw rate better the more
    /// often it steps: at 100 Hz the gain would leave about 8 % of the wheels' yaw rate in the estimate, against
    /// the paper's 1 % at 10 Hz, and the heading would take on the wheels' slip.
    pub fn step(
        &self,
        kf: &mut LinearKalman<3>,
        z: &SVector<f64, 3>,
        wheel_q_scale: f64,
    ) -> Result<SVector<f64, 3>, NotPositiveDefinite> {
        let mut q = self.q;
        q[(V_LEFT, V_LEFT)] *= wheel_q_scale;
        q[(V_RIGHT, V_RIGHT)] *= wheel_q_scale;
        kf.propagate(&self.phi, &q);
        kf.update(z, &self.h, &self.r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_stays_symmetric_positive_definite_over_many_steps() {
        let model = PaperModel::new(444.0, [1.92, 1.92, 1e-4], [0.832, 0.832, 1e-6]);
        let mut kf = LinearKalman::new(SVector::zeros(), SMatrix::identity() * 1e3);
        for k in 0..10_000 {
            let s = k as f64;
            let z = SVector::<f64, 3>::new(300.0 + (s * 0.1).sin(), 280.0, -0.05 + 1e-3 * (s * 0.37).cos());
            model.step(&mut kf, &z, 0.1).unwrap();
            assert_eq!(kf.p, kf.p.transpose());
            assert!(kf.p.cholesky().is_some(), "P lost positive definiteness at step {k}");
        }
        // The gyro dominates the yaw rate: R33 is 1e-6 against the wheels' prediction -20/444 rad/s.
        let gyro = -0.05 + 1e-3 * (9999.0f64 * 0.37).cos();
        let wheels = -20.0 / 444.0;
        assert!(
            (kf.x[YAW_RATE] - gyro).abs() < 0.15 * (wheels - gyro).abs(),
            "{} vs gyro {gyro}",
            kf.x[YAW_RATE]
        );
    }

    #[test]
    fn the_wheels_share_of_the_yaw_rate_does_not_grow_with_the_step_rate() {
        // The wheels say 0.05 rad/s, the gyro 0: the estimate's share of the wheels' yaw rate at steady state.
        let beta_l = 1.06 * 1.119 * 600.0;
        let model = PaperModel::new(beta_l, [1.92, 1.92, 1e-4], [0.832, 0.832, 1e-6]);
        let wheels_share = |wheel_q_scale: f64| {
            let mut kf = LinearKalman::new(SVector::zeros(), SMatrix::identity());
            let z = SVector::<f64, 3>::new(300.0 - 0.025 * beta_l, 300.0 + 0.025 * beta_l, 0.0);
            for _ in 0..2000 {
                model.step(&mut kf, &z, wheel_q_scale).unwrap();
            }
            kf.x[YAW_RATE] / 0.05
        };
        let papers_10_hz = wheels_share(1.0);
        let ours_100_hz = wheels_share(0.1);
        assert!(papers_10_hz > 0.005 && papers_10_hz < 0.015, "{papers_10_hz}");
        assert!(ours_100_hz > 0.005 && ours_100_hz < 0.015, "{ours_100_hz}");
    }

    #[test]
    fn a_non_positive_definite_innovation_is_refused() {
        let mut kf = LinearKalman::<3>::new(SVector::zeros(), SMatrix::zeros());
        let r = -SMatrix::<f64, 3, 3>::identity();
        let before = kf.clone();
        assert_eq!(
            kf.update(&SVector::repeat(1.0), &SMatrix::identity(), &r),
            Err(NotPositiveDefinite)
        );
        assert_eq!(kf, before);
    }
}
