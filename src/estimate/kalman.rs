use crate::model::dense::{
    check_dims_nonzero, check_pd, check_psd, check_vec, cholesky_in_place, cholesky_solve_in_place,
    mat_vec, matmul, matmul_bt, symmetrize,
};
use crate::model::{ContinuousModel, LinearModel, ModelError};
use crate::traits::{EstimatorError, InputError, StateEstimator};
use alloc::sync::Arc;

/// The plant's model about a state and an action, over a period: what a
/// [relinearised](KalmanFilterBuilder::relinearized) filter predicts with next.
type Linearization = dyn Fn(&[f64], &[f64], f64) -> Option<LinearModel> + Send + Sync;

/// Where the discrete model in force comes from.
#[derive(Clone)]
enum Source {
    Discrete,
    Continuous(ContinuousModel),
    Relinearized(Arc<Linearization>),
}

impl core::fmt::Debug for Source {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Source::Discrete => f.write_str("Discrete"),
            Source::Continuous(m) => f.debug_tuple("Continuous").field(m).finish(),
            Source::Relinearized(_) => f.write_str("Relinearized(..)"),
        }
    }
}

/// A matrix given as a diagonal (`n` values) or in full (`n·n` row-major), expanded.
fn expand(what: &'static str, v: Option<&[f64]>, n: usize) -> Result<Vec<f64>, ModelError> {
    let mut m = vec![0.0; n * n];
    match v {
        None => (0..n).for_each(|i| m[i * n + i] = 1.0),
        Some(v) if v.len() == n => {
            check_vec(what, v, n)?;
            v.iter().enumerate().for_each(|(i, x)| m[i * n + i] = *x);
        }
        Some(v) => {
            check_vec(what, v, n * n)?;
            m.copy_from_slice(v);
        }
    }
    Ok(m)
}

/// Configuration of a [`KalmanFilter`], validated by [`build`](KalmanFilterBuilder::build).
///
/// Covariances may be given as their diagonal (`n` values) or in full (`n·n` row-major,
/// symmetric).
#[derive(Clone, Debug)]
pub struct KalmanFilterBuilder {
    model: Result<LinearModel, ModelError>,
    source: Source,
    c: Vec<f64>,
    ny: usize,
    measured: Option<usize>,
    q: Option<Vec<f64>>,
    r: Option<Vec<f64>>,
    x0: Option<Vec<f64>>,
    p0: Option<Vec<f64>>,
    noise_scale: f64,
    scaled_measurements: Option<Vec<usize>>,
}

/// Builder methods `fn name(mut self, field: &[f64]) -> Self` storing a copy in `field`.
macro_rules! slice_setters {
    ($($(#[$doc:meta])* $name:ident => $field:ident;)+) => {$(
        $(#[$doc])*
        pub fn $name(mut self, $field: &[f64]) -> Self {
            self.$field = Some($field.to_vec());
            self
        }
    )+};
}

impl KalmanFilterBuilder {
    /// A filter on the discrete model `x⁺ = A x + B u + d`, measuring `y = C x + v` with
    /// `c` row-major `ny × nx`. The model's own sampling time is used; the `dt_s` passed to
    /// [`update`](StateEstimator::update) is ignored.
    pub fn new(model: LinearModel, c: &[f64], ny: usize) -> Self {
        Self::with_model(Ok(model), Source::Discrete, c, ny)
    }

    /// A filter on a continuous model discretised by zero-order hold with `ts_s` seconds;
    /// when [`update`](StateEstimator::update) is called with a different positive `dt_s`
    /// the model is re-discretised (this allocates; it happens only when `dt_s` changes).
    pub fn from_continuous(model: ContinuousModel, ts_s: f64, c: &[f64], ny: usize) -> Self {
        let discrete = model.discretize(ts_s);
        Self::with_model(discrete, Source::Continuous(model), c, ny)
    }

    /// The builder of either constructor, every option at its default.
    fn with_model(
        model: Result<LinearModel, ModelError>,
        source: Source,
        c: &[f64],
        ny: usize,
    ) -> Self {
        Self {
            model,
            source,
            c: c.to_vec(),
            ny,
            measured: None,
            q: None,
            r: None,
            x0: None,
            p0: None,
            noise_scale: 1.0,
            scaled_measurements: None,
        }
    }

    slice_setters! {
        /// Nominal process-noise covariance `Q` per step (symmetric positive semidefinite, in
        /// squared state units; `nx` diagonal values or `nx·nx`). Default identity.
        process_noise => q;

        /// Measurement-noise covariance `R` (symmetric positive definite, in squared
        /// measurement units; `ny` diagonal values or `ny·ny`). Default identity.
        measurement_noise => r;

        /// Initial estimate `x̂₀` (`nx` values). Default zeros.
        initial_state => x0;

        /// Initial covariance `P₀` (symmetric positive semidefinite; `nx` diagonal values or
        /// `nx·nx`). Default identity.
        initial_covariance => p0;
    }

    /// Successive linearisation of a nonlinear plant: before each
    /// [`update`](StateEstimator::update), `linearize(x̂, u, dt_s)` — at the current estimate
    /// `x̂`, the last action `u` and the update's `dt_s` — gives the discrete model the filter
    /// predicts with (affine terms included, e.g. the linearisation's offset). `None`, or a
    /// model of other dimensions, keeps the model in force. This replaces a continuous-model
    /// filter's re-discretisation; the model given to the constructor is the first cycle's
    /// fallback and fixes the dimensions. `update` then allocates what `linearize` allocates.
    pub fn relinearized(
        mut self,
        linearize: impl Fn(&[f64], &[f64], f64) -> Option<LinearModel> + Send + Sync + 'static,
    ) -> Self {
        self.source = Source::Relinearized(Arc::new(linearize));
        self
    }

    /// The length of the plant's measurement when the filter reads only its first `ny` values
    /// (the rest — what an inner loop uses, say — is ignored, finite or not); at least `ny`.
    /// Default `ny`.
    pub fn measurement_len(mut self, len: usize) -> Self {
        self.measured = Some(len);
        self
    }

    /// Initial scale `s` on `Q` (the filter uses `s·Q`), positive and finite. Default 1.
    pub fn noise_scale(mut self, scale: f64) -> Self {
        self.noise_scale = scale;
        self
    }

    /// The measurement components (indices below `ny`) that
    /// [`set_measurement_noise_scale`](StateEstimator::set_measurement_noise_scale) scales:
    /// the sensors a measurement-noise remedy is for. With `s` the scale and `D` diagonal with
    /// `√s` on these components and 1 elsewhere, the filter uses `D R D` (for a diagonal `R`:
    /// `s·R_ii` on these components, `R_ii` elsewhere; positive definite whenever `R` is).
    /// Default: every component.
    ///
    /// A twin's [`SensorDegradation`](crate::signal::Cause::SensorDegradation) diagnosis points
    /// at the sensors behind its channels' state `S`; naming them here keeps the remedy off
    /// the sensors that still work (the quadrotor example names its position sensor, not its
    /// velocity sensor).
    pub fn scaled_measurements(mut self, components: &[usize]) -> Self {
        self.scaled_measurements = Some(components.to_vec());
        self
    }

    /// Validates and builds the filter.
    ///
    /// # Errors
    /// [`ModelError`] naming the first invalid argument.
    pub fn build(self) -> Result<KalmanFilter, ModelError> {
        let model = self.model?;
        let (nx, nu, ny) = (model.nx(), model.nu(), self.ny);
        if ny == 0 {
            return Err(ModelError::EmptyDimension { what: "ny" });
        }
        let measured = self.measured.unwrap_or(ny);
        if measured < ny {
            return Err(ModelError::DimensionMismatch {
                what: "measurement length (at least ny)",
                expected: ny,
                got: measured,
            });
        }
        check_dims_nonzero(nx, nu)?;
        check_vec("C", &self.c, crate::model::dense::area("C", ny, nx)?)?;
        // R is ny × ny
        crate::model::dense::area("R", ny, ny)?;
        let q = expand("Q", self.q.as_deref(), nx)?;
        check_psd("Q", &q, nx)?;
        let r = expand("R", self.r.as_deref(), ny)?;
        check_pd("R", &r, ny)?;
        let p = expand("P0", self.p0.as_deref(), nx)?;
        check_psd("P0", &p, nx)?;
        let x = match self.x0 {
            None => vec![0.0; nx],
            Some(x) => {
                check_vec("x0", &x, nx)?;
                x
            }
        };
        let s = self.noise_scale;
        if !(s.is_finite() && s > 0.0) {
            return Err(ModelError::InvalidSetting {
                what: "noise scale",
                value: s,
                reason: "must be finite and > 0",
            });
        }
        let r_scaled = match &self.scaled_measurements {
            None => vec![true; ny],
            Some(components) => {
                let mut mask = vec![false; ny];
                for &i in components {
                    if i >= ny {
                        return Err(ModelError::InvalidSetting {
                            what: "scaled measurement component",
                            value: i as f64,
                            reason: "must be below ny",
                        });
                    }
                    mask[i] = true;
                }
                mask
            }
        };
        let q_eff = q.iter().map(|v| v * s).collect();
        Ok(KalmanFilter {
            nx,
            nu,
            ny,
            measured,
            source: self.source,
            model,
            c: self.c,
            q_nom: q,
            q_eff,
            r_nom: r.clone(),
            r,
            r_scale: 1.0,
            r_scaled,
            noise_scale: s,
            x,
            p,
            innovation: vec![f64::NAN; ny],
            s_cov: vec![f64::NAN; ny * ny],
            nis: f64::NAN,
            gain: vec![0.0; nx * ny],
            last_action: vec![0.0; nu],
            x_pred: vec![0.0; nx],
            t1: vec![0.0; nx * nx],
            t2: vec![0.0; nx * nx],
            pct: vec![0.0; nx * ny],
            kr: vec![0.0; nx * ny],
            s_chol: vec![0.0; ny * ny],
            ty: vec![0.0; ny],
            updates: 0,
            skipped: 0,
        })
    }
}

/// A linear Kalman filter implementing [`StateEstimator`].
///
/// Model `x_{k+1} = A x_k + B u_k + d + w_k`, `y_k = C x_k + v_k` with `w ~ N(0, s·Q)`,
/// `v ~ N(0, R)`. The scale `s` ([`noise_scale`](StateEstimator::noise_scale), 1 by
/// default) is what the twin adjusts (eq. 12 of the paper,
/// [`Parameter::EstimatorNoiseScale`](crate::traits::Parameter)).
///
/// Each [`update`](StateEstimator::update) predicts under the last action and corrects
/// with the measurement:
///
/// ```text
/// x⁻ = A x + B u + d,             P⁻ = A P Aᵀ + s·Q
/// e  = y − C x⁻,                  S  = C P⁻ Cᵀ + R
/// K  = P⁻ Cᵀ S⁻¹,                 x  = x⁻ + K e
/// P  = (I − K C) P⁻ (I − K C)ᵀ + K R Kᵀ      (Joseph form, then symmetrised)
/// ```
///
/// The innovation `e`, its covariance `S`, the normalised innovation squared
/// `eᵀ S⁻¹ e` (χ²-distributed with `ny` degrees of freedom when the filter is consistent)
/// and the gain `K` are kept for monitoring (e.g. an innovation CUSUM).
///
/// * A non-finite measurement: the filter only predicts (`x = x⁻`, `P = P⁻`), the
///   innovation and NIS become NaN, and [`EstimatorError::Input`] is returned with the
///   propagated estimate written.
/// * A non-finite action: the last finite action is held for the prediction, the
///   measurement is still used, and [`EstimatorError::Input`] is returned.
/// * A singular innovation covariance: prediction only,
///   [`EstimatorError::SingularInnovation`].
/// * Wrong slice lengths: [`EstimatorError::Input`], nothing changes.
///
/// `update` performs no allocation (except when a continuous-model filter re-discretises
/// because `dt_s` changed).
///
/// # Example
///
/// ```
/// use infotwin::estimate::KalmanFilter;
/// use infotwin::mpc::LinearModel;
/// use infotwin::traits::StateEstimator;
///
/// // constant velocity, position measured
/// let model = LinearModel::new(2, 1, &[1.0, 0.1, 0.0, 1.0], &[0.0, 0.0], 0.1)?;
/// let mut kf = KalmanFilter::builder(model, &[1.0, 0.0], 1)
///     .process_noise(&[1e-4, 1e-3])
///     .measurement_noise(&[0.01])
///     .build()?;
/// let mut x = [0.0; 2];
/// for k in 0..200 {
///     let position = 0.5 * (k as f64 + 1.0) * 0.1; // true velocity 0.5
///     kf.update(&[position], &[0.0], 0.1, &mut x)?;
/// }
/// assert!((x[1] - 0.5).abs() < 1e-2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct KalmanFilter {
    nx: usize,
    nu: usize,
    ny: usize,
    /// Length of the measurement `update` takes (its first `ny` values are read).
    measured: usize,
    source: Source,
    model: LinearModel,
    c: Vec<f64>,
    q_nom: Vec<f64>,
    q_eff: Vec<f64>,
    r: Vec<f64>,
    /// `R` as built; `r` is `D r_nom D` with `D_ii = √r_scale` where `r_scaled[i]`, else 1.
    r_nom: Vec<f64>,
    r_scale: f64,
    r_scaled: Vec<bool>,
    noise_scale: f64,
    x: Vec<f64>,
    p: Vec<f64>,
    innovation: Vec<f64>,
    s_cov: Vec<f64>,
    nis: f64,
    gain: Vec<f64>,
    last_action: Vec<f64>,
    // scratch
    x_pred: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
    pct: Vec<f64>,
    kr: Vec<f64>,
    s_chol: Vec<f64>,
    ty: Vec<f64>,
    updates: u64,
    skipped: u64,
}

impl KalmanFilter {
    /// A builder on a discrete model; see [`KalmanFilterBuilder::new`].
    pub fn builder(model: LinearModel, c: &[f64], ny: usize) -> KalmanFilterBuilder {
        KalmanFilterBuilder::new(model, c, ny)
    }

    /// A builder on a continuous model; see [`KalmanFilterBuilder::from_continuous`].
    pub fn builder_continuous(
        model: ContinuousModel,
        ts_s: f64,
        c: &[f64],
        ny: usize,
    ) -> KalmanFilterBuilder {
        KalmanFilterBuilder::from_continuous(model, ts_s, c, ny)
    }

    /// Input dimension `nu`.
    pub fn input_dim(&self) -> usize {
        self.nu
    }

    /// The discrete model in force.
    pub fn model(&self) -> &LinearModel {
        &self.model
    }

    /// Replaces the discrete model (same `nx`, `nu`), e.g. after the controller's sampling
    /// time changed. A continuous-model filter keeps re-discretising its own model when
    /// `dt_s` changes.
    ///
    /// # Errors
    /// [`ModelError::DimensionMismatch`]; the model is then unchanged.
    pub fn set_model(&mut self, model: LinearModel) -> Result<(), ModelError> {
        if model.nx() != self.nx {
            return Err(ModelError::DimensionMismatch {
                what: "model nx",
                expected: self.nx,
                got: model.nx(),
            });
        }
        if model.nu() != self.nu {
            return Err(ModelError::DimensionMismatch {
                what: "model nu",
                expected: self.nu,
                got: model.nu(),
            });
        }
        self.model = model;
        Ok(())
    }

    /// Current estimate `x̂`.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// Current covariance `P` (row-major `nx × nx`, symmetric).
    pub fn covariance(&self) -> &[f64] {
        &self.p
    }

    /// Innovation covariance `S = C P⁻ Cᵀ + R` of the last update (row-major `ny × ny`;
    /// NaN before the first update and after a skipped correction).
    pub fn innovation_covariance(&self) -> &[f64] {
        &self.s_cov
    }

    /// Normalised innovation squared `eᵀ S⁻¹ e` of the last update (NaN before the first
    /// update and after a skipped correction).
    pub fn normalized_innovation_squared(&self) -> f64 {
        self.nis
    }

    /// Kalman gain `K` of the last correction (row-major `nx × ny`; zeros before the first).
    pub fn gain(&self) -> &[f64] {
        &self.gain
    }

    /// Nominal process-noise covariance `Q` (row-major `nx × nx`).
    pub fn process_noise_nominal(&self) -> &[f64] {
        &self.q_nom
    }

    /// Process-noise covariance in force, `s·Q` (row-major `nx × nx`).
    pub fn process_noise(&self) -> &[f64] {
        &self.q_eff
    }

    /// Measurement-noise covariance in force: `r·R` with the scale `r` of
    /// [`set_measurement_noise_scale`](StateEstimator::set_measurement_noise_scale) (1 unless
    /// set), on the components of
    /// [`scaled_measurements`](KalmanFilterBuilder::scaled_measurements) only (row-major
    /// `ny × ny`).
    pub fn measurement_noise(&self) -> &[f64] {
        &self.r
    }

    /// Number of corrections performed.
    pub fn corrections(&self) -> u64 {
        self.updates
    }

    /// Number of updates that only predicted (bad measurement or singular `S`).
    pub fn skipped_corrections(&self) -> u64 {
        self.skipped
    }

    /// Resets the estimate and covariance.
    ///
    /// # Errors
    /// [`ModelError`] on a bad `x0` or `p0` (diagonal or full); nothing changes then.
    pub fn reset(&mut self, x0: &[f64], p0: &[f64]) -> Result<(), ModelError> {
        check_vec("x0", x0, self.nx)?;
        let p = expand("P0", Some(p0), self.nx)?;
        check_psd("P0", &p, self.nx)?;
        self.x.copy_from_slice(x0);
        self.p = p;
        self.innovation.iter_mut().for_each(|v| *v = f64::NAN);
        self.s_cov.iter_mut().for_each(|v| *v = f64::NAN);
        self.nis = f64::NAN;
        Ok(())
    }

    /// The model for the coming prediction: re-discretised when `dt_s` changed (continuous
    /// source), or relinearised at the estimate under `last_action`.
    fn refresh_model(&mut self, last_action: &[f64], dt_s: f64) {
        match &self.source {
            Source::Discrete => {}
            Source::Continuous(cm) => {
                let ts = self.model.sampling_time_s();
                if dt_s.is_finite() && dt_s > 0.0 && (dt_s - ts).abs() > 1e-12 * ts {
                    if let Ok(m) = cm.discretize(dt_s) {
                        self.model = m;
                    }
                }
            }
            Source::Relinearized(linearize) => {
                if let Some(m) = linearize(&self.x, last_action, dt_s) {
                    let _ = self.set_model(m);
                }
            }
        }
    }

    /// Prediction step into `x_pred` and `t2` (= `P⁻`).
    fn predict(&mut self) {
        let nx = self.nx;
        self.model
            .step(&self.x, &self.last_action, &mut self.x_pred);
        matmul(&mut self.t1, self.model.a(), &self.p, nx, nx, nx);
        matmul_bt(&mut self.t2, &self.t1, self.model.a(), nx, nx, nx);
        for (p, q) in self.t2.iter_mut().zip(&self.q_eff) {
            *p += q;
        }
        symmetrize(&mut self.t2, nx);
    }

    fn skip_correction(&mut self) {
        self.x.copy_from_slice(&self.x_pred);
        self.p.copy_from_slice(&self.t2);
        self.innovation.iter_mut().for_each(|v| *v = f64::NAN);
        self.s_cov.iter_mut().for_each(|v| *v = f64::NAN);
        self.nis = f64::NAN;
        self.skipped += 1;
    }

    /// Correction with `y`; returns false when `S` is not positive definite.
    fn correct(&mut self, y: &[f64]) -> bool {
        let (nx, ny) = (self.nx, self.ny);
        // e = y − C x⁻
        mat_vec(&mut self.innovation, &self.c, &self.x_pred, ny, nx);
        for (e, yi) in self.innovation.iter_mut().zip(y) {
            *e = yi - *e;
        }
        // PCᵀ = P⁻ Cᵀ (nx × ny);  S = C PCᵀ + R
        matmul_bt(&mut self.pct, &self.t2, &self.c, nx, nx, ny);
        matmul(&mut self.s_cov, &self.c, &self.pct, ny, nx, ny);
        for (s, r) in self.s_cov.iter_mut().zip(&self.r) {
            *s += r;
        }
        symmetrize(&mut self.s_cov, ny);
        self.s_chol.copy_from_slice(&self.s_cov);
        if !cholesky_in_place(&mut self.s_chol, ny) {
            return false;
        }
        // K rows: S kᵢ = (PCᵀ)ᵢ  (S symmetric)
        self.kr.copy_from_slice(&self.pct);
        for row in self.kr.chunks_exact_mut(ny) {
            cholesky_solve_in_place(&self.s_chol, ny, row);
        }
        if self.kr.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.gain.copy_from_slice(&self.kr);
        // x = x⁻ + K e
        mat_vec(&mut self.x, &self.gain, &self.innovation, nx, ny);
        for (x, xp) in self.x.iter_mut().zip(&self.x_pred) {
            *x += xp;
        }
        // NIS = eᵀ S⁻¹ e
        self.ty.copy_from_slice(&self.innovation);
        cholesky_solve_in_place(&self.s_chol, ny, &mut self.ty);
        self.nis = self
            .innovation
            .iter()
            .zip(&self.ty)
            .map(|(a, b)| a * b)
            .sum();
        // Joseph form: t1 = I − K C;  p = t1 P⁻ t1ᵀ + K R Kᵀ
        matmul(&mut self.t1, &self.gain, &self.c, nx, ny, nx);
        for (i, v) in self.t1.iter_mut().enumerate() {
            *v = if i % (nx + 1) == 0 { 1.0 - *v } else { -*v };
        }
        // p ← t1 P⁻  (P⁻ lives in t2)
        matmul(&mut self.p, &self.t1, &self.t2, nx, nx, nx);
        // t2 ← (t1 P⁻) t1ᵀ
        matmul_bt(&mut self.t2, &self.p, &self.t1, nx, nx, nx);
        // kr = K R;  p ← kr Kᵀ
        matmul(&mut self.kr, &self.gain, &self.r, nx, ny, ny);
        matmul_bt(&mut self.p, &self.kr, &self.gain, nx, ny, nx);
        for (p, t) in self.p.iter_mut().zip(&self.t2) {
            *p += t;
        }
        symmetrize(&mut self.p, nx);
        self.updates += 1;
        true
    }
}

impl StateEstimator for KalmanFilter {
    fn measurement_dim(&self) -> usize {
        self.measured
    }

    fn state_dim(&self) -> usize {
        self.nx
    }

    fn update(
        &mut self,
        measurement: &[f64],
        last_action: &[f64],
        dt_s: f64,
        estimate: &mut [f64],
    ) -> Result<(), EstimatorError> {
        InputError::check_len("measurement", measurement, self.measured)?;
        InputError::check_len("last_action", last_action, self.nu)?;
        InputError::check_len("estimate", estimate, self.nx)?;
        let measurement = &measurement[..self.ny];

        self.refresh_model(last_action, dt_s);
        let bad_action = InputError::check_finite("last_action", last_action);
        if bad_action.is_ok() {
            self.last_action.copy_from_slice(last_action);
        }
        self.predict();

        let result = if let Err(e) = InputError::check_finite("measurement", measurement) {
            self.skip_correction();
            Err(e.into())
        } else if !self.correct(measurement) {
            self.skip_correction();
            Err(EstimatorError::SingularInnovation)
        } else {
            bad_action.map_err(EstimatorError::from)
        };
        estimate.copy_from_slice(&self.x);
        result
    }

    fn innovation(&self) -> &[f64] {
        &self.innovation
    }

    fn noise_scale(&self) -> f64 {
        self.noise_scale
    }

    fn set_noise_scale(&mut self, scale: f64) -> bool {
        rescale(&mut self.q_eff, &self.q_nom, scale, &mut self.noise_scale)
    }

    fn measurement_noise_scale(&self) -> f64 {
        self.r_scale
    }

    fn set_measurement_noise_scale(&mut self, scale: f64) -> bool {
        if !(scale.is_finite() && scale > 0.0) {
            return false;
        }
        self.r_scale = scale;
        let root = scale.sqrt();
        let ny = self.ny;
        for i in 0..ny {
            let fi = if self.r_scaled[i] { root } else { 1.0 };
            for j in 0..ny {
                let fj = if self.r_scaled[j] { root } else { 1.0 };
                self.r[i * ny + j] = self.r_nom[i * ny + j] * fi * fj;
            }
        }
        true
    }
}

/// `effective = scale · nominal` and `current = scale` when `scale` is positive and finite
/// (true); otherwise nothing changes (false).
fn rescale(effective: &mut [f64], nominal: &[f64], scale: f64, current: &mut f64) -> bool {
    if !(scale.is_finite() && scale > 0.0) {
        return false;
    }
    *current = scale;
    for (e, n) in effective.iter_mut().zip(nominal) {
        *e = n * scale;
    }
    true
}
