//! One exponentially weighted least-squares problem with a covariance bound, an outlier
//! gate and a batch-means (sandwich) standard deviation: the core both RLS identifiers share.
#![allow(non_snake_case)]

use nalgebra::{SMatrix, SVector};

fn sq(v: f64) -> f64 {
    v * v
}

/// A-priori residuals beyond this many standard deviations are outliers.
const OUTLIER_GATE: f64 = 8.0;
/// Largest `φᵀ P φ / λ` of an update.
const MAX_SHRINK: f64 = 1e10;
/// Updates before the outlier gate applies (the residual power is known by then).
const GATE_AFTER_UPDATES: u64 = 200;

/// One exponentially weighted least-squares problem in `N` scaled parameters.
#[derive(Debug, Clone, Copy)]
pub struct RlsCore<const N: usize> {
    /// Estimate, in units of `scale`.
    theta: SVector<f64, N>,
    scale: SVector<f64, N>,
    P: SMatrix<f64, N, N>,
    lambda: f64,
    trace_max: f64,
    /// Exponentially weighted mean of the squared a-priori residual.
    residual_power: f64,
    updates: u64,
    /// The score `φ e` (scaled) summed over the current block of `block` updates.
    block_sum: SVector<f64, N>,
    block_len: usize,
    block: usize,
    /// The long-run covariance of the score per update, `E[G Gᵀ] / block` over blocks
    /// (batch means), exponentially weighted like the estimate itself.
    omega: SMatrix<f64, N, N>,
    blocks: u64,
    /// `Σ λ^(2(n-k))` over the updates: the effective number of them in the estimate.
    n_eff: f64,
    /// The estimate for a second output learnt with the same gains (scaled), where one is
    /// kept ([`Self::with_shadow`]): what the same regression makes of another reading of
    /// the output.
    shadow: Option<SVector<f64, N>>,
}

/// Blocks of scores before the batch-means covariance replaces the white-residual formula.
const MIN_BLOCKS: u64 = 8;

impl<const N: usize> RlsCore<N> {
    /// Starts from `theta0` (physical units), each with relative uncertainty about 1,
    /// forgetting factor `lambda`.
    pub fn new(theta0: SVector<f64, N>, scale: SVector<f64, N>, lambda: f64) -> Self {
        Self {
            theta: theta0.component_div(&scale),
            scale,
            P: SMatrix::identity(),
            lambda,
            trace_max: 100.0 * N as f64,
            residual_power: 0.0,
            updates: 0,
            block_sum: SVector::zeros(),
            block_len: 0,
            block: 64,
            omega: SMatrix::zeros(),
            blocks: 0,
            n_eff: 0.0,
            shadow: None,
        }
    }

    /// The same problem keeping a second output's estimate too, learnt with the same gains
    /// ([`Self::update_pair`]), from the same start.
    pub fn with_shadow(mut self) -> Self {
        self.shadow = Some(self.theta);
        self
    }

    /// The second output's estimate in physical units, where one is kept.
    pub fn shadow(&self) -> Option<SVector<f64, N>> {
        self.shadow.map(|s| s.component_mul(&self.scale))
    }

    /// Sets the block length of the batch-means covariance [updates]: several times the
    /// residuals' correlation time, so that block sums are nearly independent.
    pub fn with_block(mut self, block: usize) -> Self {
        self.block = block.max(2);
        self
    }

    /// The same problem with forgetting factor `lambda` (before any update).
    pub fn with_forgetting(mut self, lambda: f64) -> Self {
        self.lambda = lambda;
        self
    }

    /// The estimate in physical units.
    pub fn theta(&self) -> SVector<f64, N> {
        self.theta.component_mul(&self.scale)
    }

    /// One observation `y = φᵀ θ + e` (physical regressors). Returns the a-priori residual.
    #[inline]
    pub fn update(&mut self, phi: &SVector<f64, N>, y: f64) -> f64 {
        self.update_pair(phi, y, y)
    }

    /// One observation `y` of the output and `y2` of the second (kept with
    /// [`Self::with_shadow`]), with the same regressors; the second is learnt with the
    /// first's gain wherever the first is, so that the two estimates differ by what the
    /// outputs' difference makes of them. Returns the first's a-priori residual.
    #[inline]
    pub fn update_pair(&mut self, phi: &SVector<f64, N>, y: f64, y2: f64) -> f64 {
        let phi = phi.component_mul(&self.scale);
        let e = y - phi.dot(&self.theta);
        let p_phi = self.P * phi;
        let s = self.lambda + phi.dot(&p_phi);
        if !(s > 0.0 && s.is_finite() && e.is_finite()) {
            return 0.0;
        }
        // The a-priori residual's variance is about σ² s / λ. Beyond the gate it is an
        // outlier (a sensor's jump, an impact): no update, and it enters the residual
        // power clipped at g² σ², so that a lasting change opens the gate again within
        // some hundreds of samples (the power grows by 1 + (1 - λ)(g² - 1) a sample).
        let limit = sq(OUTLIER_GATE) * self.residual_power;
        // A sample that alone would shrink the variance along its regressor by more than
        // MAX_SHRINK is no measurement (an extreme input): it would leave P numerically
        // singular (correlations of 1 - 1e-16), from which forgetting takes minutes.
        let outlier = (self.updates >= GATE_AFTER_UPDATES && e * e * self.lambda / s > limit)
            || (s - self.lambda) / self.lambda > MAX_SHRINK;
        let a = 1.0 - self.lambda;
        let weight = a.max(1.0 / (self.updates + 1) as f64);
        // A finite residual can still overflow its square.
        let e2 = if outlier { limit } else { e * e }.min(f64::MAX);
        self.residual_power += weight * (e2 - self.residual_power);
        if outlier {
            return e;
        }
        let k = p_phi / s;
        let theta = self.theta + k * e;
        // Joseph form, (I - k φᵀ) P (I - k φᵀ)ᵀ + λ k kᵀ: a sum of positive semi-definite
        // terms, which stays so in floating point also when φᵀ P φ ≫ λ (the short form
        // P - k φᵀ P then cancels catastrophically and can lose definiteness).
        let I_kphi = SMatrix::<f64, N, N>::identity() - k * phi.transpose();
        let P =
            (I_kphi * self.P * I_kphi.transpose() + k * k.transpose() * self.lambda) / self.lambda;
        let mut P = (P + P.transpose()) * 0.5;
        let trace = P.trace();
        if trace > self.trace_max {
            P *= self.trace_max / trace;
        }
        // A regressor far beyond anything seen (an extreme input) can still round P out of
        // positive definiteness: such an update is discarded whole. Only an update that
        // shrinks the variance along φ a thousand-fold or more can do that (the Joseph form
        // is a sum of positive semi-definite terms): the Cholesky check runs for those.
        let risky = (s - self.lambda) / self.lambda > 1e3 || (0..N).any(|i| !(P[(i, i)] > 0.0));
        if !theta.iter().all(|v| v.is_finite()) || (risky && nalgebra::Cholesky::new(P).is_none()) {
            return e;
        }
        if let Some(shadow) = &mut self.shadow {
            let e2 = y2 - phi.dot(shadow);
            let next = *shadow + k * e2;
            if next.iter().all(|v| v.is_finite()) {
                *shadow = next;
            }
        }
        self.theta = theta;
        self.P = P;
        self.updates += 1;
        self.n_eff = self.lambda * self.lambda * self.n_eff + 1.0;
        self.block_sum += phi * e;
        self.block_len += 1;
        if self.block_len == self.block {
            let g = self.block_sum;
            let sample = g * g.transpose() / self.block as f64;
            let forget = 1.0 - self.lambda.powi(self.block as i32);
            let w = forget.max(1.0 / (self.blocks + 1) as f64);
            self.omega += (sample - self.omega) * w;
            self.blocks += 1;
            self.block_sum = SVector::zeros();
            self.block_len = 0;
        }
        e
    }

    /// Standard deviations of the estimate (physical units), for residuals correlated over
    /// about `correlation` samples.
    ///
    /// Math note: the error of the (exponentially weighted) estimate is
    /// `P Σ λ^(n-k) φ_k e_k`. With the score `g = φ e` correlated over some samples (every
    /// signal is filtered) its covariance is `P Ω P · Σ λ^(2(n-k))`, the sandwich, with `Ω`
    /// the score's long-run covariance per sample, estimated by batch means (block sums of
    /// `g` over blocks several correlation times long). Until enough blocks are in, the
    /// white-residual formula `σ² τ P / (1 + λ)` with `τ = correlation` stands in. Before
    /// the first update, the prior's `sqrt(P) scale`.
    pub fn std(&self, correlation: f64) -> SVector<f64, N> {
        if self.updates == 0 {
            // No data yet: the prior's (the starting value's), not the zero of an empty
            // residual power.
            return SVector::from_fn(|i, _| self.P[(i, i)].max(0.0).sqrt() * self.scale[i].abs());
        }
        if self.blocks >= MIN_BLOCKS {
            let cov = self.P * self.omega * self.P * self.n_eff;
            return SVector::from_fn(|i, _| cov[(i, i)].max(0.0).sqrt() * self.scale[i].abs());
        }
        // Exponentially weighted LS: Cov θ ≈ σ² P / (1 + λ).
        let var = self.residual_power * correlation.max(1.0) / (1.0 + self.lambda);
        SVector::from_fn(|i, _| (var * self.P[(i, i)].max(0.0)).sqrt() * self.scale[i].abs())
    }

    /// The covariance of the scaled estimate (for checks).
    pub fn covariance(&self) -> SMatrix<f64, N, N> {
        self.P
    }

    /// Updates so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }
}
