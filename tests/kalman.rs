//! Linear Kalman filter: convergence, steady-state gain, noise scale, bad measurements,
//! allocation-free updates. Needs only the `model` feature (no QP solver).
#![cfg(feature = "model")]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use infotwin::estimate::KalmanFilter;
use infotwin::model::ModelError;
use infotwin::model::{dare, ContinuousModel, LinearModel, RiccatiSettings};
use infotwin::traits::{EstimatorError, InputError, StateEstimator};

// ------------------------------------------------ allocation counter (this thread only)

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised
// thread-local `Cell` without destructor, so touching it does not allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// ------------------------------------------------ deterministic Gaussian noise

struct Noise {
    state: u64,
    spare: Option<f64>,
}

impl Noise {
    fn new(seed: u64) -> Self {
        Self {
            state: seed,
            spare: None,
        }
    }

    /// Uniform in (0, 1) from a 64-bit LCG (Knuth's MMIX constants), top 53 bits.
    fn uniform(&mut self) -> f64 {
        self.state = self
            .state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal by Box–Muller.
    fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let th = 2.0 * std::f64::consts::PI * u2;
        self.spare = Some(r * th.sin());
        r * th.cos()
    }
}

// ------------------------------------------------ constant-velocity model

const TS: f64 = 0.1;
const A: [f64; 4] = [1.0, TS, 0.0, 1.0];
const C: [f64; 2] = [1.0, 0.0];
const Q: [f64; 4] = [1e-6, 0.0, 0.0, 1e-4];
const R: f64 = 0.04;

fn cv_model() -> LinearModel {
    LinearModel::new(2, 1, &A, &[0.5 * TS * TS, TS], TS).unwrap()
}

fn cv_filter() -> KalmanFilter {
    KalmanFilter::builder(cv_model(), &C, 1)
        .process_noise(&Q)
        .measurement_noise(&[R])
        .initial_state(&[0.0, 0.0])
        .initial_covariance(&[10.0, 10.0])
        .build()
        .unwrap()
}

/// Steady-state gain from the filter Riccati equation `P = A P Aᵀ − … + Q` (the dual DARE).
fn steady_state_gain(q: &[f64]) -> [f64; 2] {
    let at = [A[0], A[2], A[1], A[3]];
    let s = dare(&at, &C, q, &[R], 2, 1, &RiccatiSettings::default()).unwrap();
    let p = &s.p;
    let pct = [p[0], p[2]]; // P Cᵀ with C = [1, 0]
    let sy = p[0] + R;
    [pct[0] / sy, pct[1] / sy]
}

#[test]
fn converges_on_noisy_positions() {
    let mut kf = cv_filter();
    let mut noise = Noise::new(7);
    let mut x = [1.0, 0.8]; // truth
    let mut est = [0.0; 2];
    let (mut nis_sum, mut sq_err_v, mut n) = (0.0, 0.0, 0usize);
    for k in 0..3000 {
        // truth with process noise, position measured with noise
        let w0 = Q[0].sqrt() * noise.normal();
        let w1 = Q[3].sqrt() * noise.normal();
        x = [x[0] + TS * x[1] + w0, x[1] + w1];
        let y = x[0] + R.sqrt() * noise.normal();
        kf.update(&[y], &[0.0], TS, &mut est).unwrap();
        assert_eq!(kf.innovation().len(), 1);
        if k >= 200 {
            nis_sum += kf.normalized_innovation_squared();
            sq_err_v += (est[1] - x[1]).powi(2);
            n += 1;
        }
    }
    let nis = nis_sum / n as f64;
    assert!((0.9..1.1).contains(&nis), "mean NIS {nis}");
    // velocity error consistent with the filter's own variance
    let rmse_v = (sq_err_v / n as f64).sqrt();
    let sigma_v = kf.covariance()[3].sqrt();
    assert!(
        rmse_v < 1.5 * sigma_v && rmse_v > 0.5 * sigma_v,
        "{rmse_v} vs {sigma_v}"
    );
    assert_eq!(kf.corrections(), 3000);
}

#[test]
fn steady_state_gain_matches_dare() {
    let mut kf = cv_filter();
    let mut noise = Noise::new(11);
    let mut est = [0.0; 2];
    for _ in 0..1000 {
        kf.update(&[noise.normal()], &[0.0], TS, &mut est).unwrap();
    }
    let k = steady_state_gain(&Q);
    let g = kf.gain();
    assert!(
        (g[0] - k[0]).abs() < 1e-9 && (g[1] - k[1]).abs() < 1e-9,
        "{g:?} vs {k:?}"
    );
    // covariance symmetric (exactly) and innovation covariance = C P⁻ Cᵀ + R > R
    let p = kf.covariance();
    assert_eq!(p[1], p[2]);
    assert!(kf.innovation_covariance()[0] > R);
}

#[test]
fn noise_scale_scales_q() {
    let mut kf = cv_filter();
    assert_eq!(kf.noise_scale(), 1.0);
    assert!(kf.set_noise_scale(4.0));
    assert_eq!(kf.noise_scale(), 4.0);
    let expected: Vec<f64> = Q.iter().map(|v| 4.0 * v).collect();
    assert_eq!(kf.process_noise(), &expected[..]);
    assert_eq!(kf.process_noise_nominal(), &Q[..]);
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(!kf.set_noise_scale(bad));
        assert_eq!(kf.noise_scale(), 4.0);
    }
    // the steady state follows the scaled Q: a larger Q gives a larger gain
    let mut est = [0.0; 2];
    for _ in 0..1000 {
        kf.update(&[0.0], &[0.0], TS, &mut est).unwrap();
    }
    let k4 = steady_state_gain(&expected);
    let k1 = steady_state_gain(&Q);
    assert!((kf.gain()[0] - k4[0]).abs() < 1e-9);
    assert!(k4[0] > k1[0]);
    // and the builder's initial scale
    let kf = KalmanFilter::builder(cv_model(), &C, 1)
        .process_noise(&Q)
        .noise_scale(0.5)
        .build()
        .unwrap();
    assert_eq!(kf.process_noise()[3], 0.5 * Q[3]);
}

#[test]
fn nan_measurement_propagates_only() {
    let mut kf = cv_filter();
    let mut est = [0.0; 2];
    for k in 0..20 {
        kf.update(&[0.1 * k as f64], &[0.0], TS, &mut est).unwrap();
    }
    let x = kf.state().to_vec();
    let p = kf.covariance().to_vec();
    let u = 0.3;
    let r = kf.update(&[f64::NAN], &[u], TS, &mut est);
    assert_eq!(
        r,
        Err(EstimatorError::Input(InputError::NonFinite {
            what: "measurement",
            index: 0
        }))
    );
    // x⁻ = A x + B u
    let xp = [x[0] + TS * x[1] + 0.5 * TS * TS * u, x[1] + TS * u];
    assert!((est[0] - xp[0]).abs() < 1e-15 && (est[1] - xp[1]).abs() < 1e-15);
    assert_eq!(kf.state(), &est[..]);
    // P⁻ = A P Aᵀ + Q
    let app = [
        p[0] + TS * (p[1] + p[2]) + TS * TS * p[3] + Q[0],
        p[1] + TS * p[3],
        p[2] + TS * p[3],
        p[3] + Q[3],
    ];
    for (a, b) in kf.covariance().iter().zip(&app) {
        assert!((a - b).abs() < 1e-14);
    }
    assert!(kf.innovation()[0].is_nan());
    assert!(kf.normalized_innovation_squared().is_nan());
    assert_eq!(kf.skipped_corrections(), 1);
    // recovers on the next good measurement
    kf.update(&[2.0], &[0.0], TS, &mut est).unwrap();
    assert!(kf.innovation()[0].is_finite());
    assert!(est.iter().all(|v| v.is_finite()));
}

#[test]
fn nan_action_holds_the_last_action() {
    let mut a = cv_filter();
    let mut b = cv_filter();
    let (mut ea, mut eb) = ([0.0; 2], [0.0; 2]);
    a.update(&[0.0], &[1.0], TS, &mut ea).unwrap();
    b.update(&[0.0], &[1.0], TS, &mut eb).unwrap();
    a.update(&[0.1], &[1.0], TS, &mut ea).unwrap();
    let r = b.update(&[0.1], &[f64::NAN], TS, &mut eb);
    assert_eq!(
        r,
        Err(EstimatorError::Input(InputError::NonFinite {
            what: "last_action",
            index: 0
        }))
    );
    assert_eq!(ea, eb);
}

#[test]
fn wrong_lengths_change_nothing() {
    let mut kf = cv_filter();
    let mut est = [7.0; 2];
    assert!(matches!(
        kf.update(&[0.0, 1.0], &[0.0], TS, &mut est),
        Err(EstimatorError::Input(InputError::DimensionMismatch {
            what: "measurement",
            ..
        }))
    ));
    assert!(matches!(
        kf.update(&[0.0], &[], TS, &mut est),
        Err(EstimatorError::Input(InputError::DimensionMismatch {
            what: "last_action",
            ..
        }))
    ));
    let mut short = [0.0; 1];
    assert!(matches!(
        kf.update(&[0.0], &[0.0], TS, &mut short),
        Err(EstimatorError::Input(InputError::DimensionMismatch {
            what: "estimate",
            ..
        }))
    ));
    assert_eq!(est, [7.0; 2]);
    assert_eq!(kf.state(), &[0.0, 0.0]);
    assert_eq!(kf.corrections(), 0);
    assert_eq!(kf.measurement_dim(), 1);
    assert_eq!(kf.state_dim(), 2);
    assert_eq!(kf.input_dim(), 1);
}

#[test]
fn update_does_not_allocate() {
    let mut kf = cv_filter();
    let mut est = [0.0; 2];
    kf.update(&[0.0], &[0.0], TS, &mut est).unwrap();
    let before = allocations();
    for k in 0..100 {
        let y = if k % 10 == 3 {
            f64::NAN
        } else {
            0.01 * k as f64
        };
        let _ = kf.update(&[y], &[0.1], TS, &mut est);
        std::hint::black_box(kf.innovation());
    }
    assert_eq!(allocations() - before, 0);
    // the counter does count
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before && v.len() == 16);
}

#[test]
fn continuous_model_rediscretises_with_dt() {
    let cm = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, 0.0], &[0.0, 1.0]).unwrap();
    let mut kf = KalmanFilter::builder_continuous(cm, TS, &C, 1)
        .measurement_noise(&[R])
        .build()
        .unwrap();
    assert_eq!(kf.model().a(), &[1.0, TS, 0.0, 1.0]);
    let mut est = [0.0; 2];
    kf.update(&[0.0], &[0.0], 0.05, &mut est).unwrap();
    assert_eq!(kf.model().sampling_time_s(), 0.05);
    assert_eq!(kf.model().a(), &[1.0, 0.05, 0.0, 1.0]);
    // a discrete-model filter ignores dt and can be given a new model
    let mut kf = cv_filter();
    kf.update(&[0.0], &[0.0], 0.05, &mut est).unwrap();
    assert_eq!(kf.model().sampling_time_s(), TS);
    let m = LinearModel::new(2, 1, &[1.0, 0.2, 0.0, 1.0], &[0.02, 0.2], 0.2).unwrap();
    kf.set_model(m).unwrap();
    assert_eq!(kf.model().sampling_time_s(), 0.2);
    let wrong = LinearModel::new(1, 1, &[1.0], &[1.0], 0.1).unwrap();
    assert!(matches!(
        kf.set_model(wrong),
        Err(ModelError::DimensionMismatch { .. })
    ));
}

#[test]
fn builder_validation() {
    let b = || KalmanFilter::builder(cv_model(), &C, 1);
    assert!(matches!(
        KalmanFilter::builder(cv_model(), &[1.0], 1).build(),
        Err(ModelError::DimensionMismatch { what: "C", .. })
    ));
    assert!(matches!(
        KalmanFilter::builder(cv_model(), &[], 0).build(),
        Err(ModelError::EmptyDimension { .. })
    ));
    assert!(matches!(
        b().measurement_noise(&[0.0]).build(),
        Err(ModelError::NotPositiveDefinite { what: "R" })
    ));
    assert!(matches!(
        b().process_noise(&[1.0, 2.0, 2.0, 1.0]).build(),
        Err(ModelError::NotPositiveSemidefinite { what: "Q" })
    ));
    assert!(matches!(
        b().process_noise(&[1.0, 0.1, 0.2, 1.0]).build(),
        Err(ModelError::NotSymmetric { what: "Q" })
    ));
    assert!(matches!(
        b().initial_state(&[f64::NAN, 0.0]).build(),
        Err(ModelError::NonFinite { what: "x0", .. })
    ));
    assert!(matches!(
        b().initial_covariance(&[1.0, -1.0]).build(),
        Err(ModelError::NotPositiveSemidefinite { what: "P0" })
    ));
    assert_eq!(
        b().noise_scale(0.0).build().unwrap_err(),
        ModelError::InvalidSetting {
            what: "noise scale",
            value: 0.0,
            reason: "must be finite and > 0"
        }
    );
    let cm = ContinuousModel::new(1, 1, &[0.0], &[1.0]).unwrap();
    assert!(matches!(
        KalmanFilter::builder_continuous(cm, -1.0, &[1.0], 1).build(),
        Err(ModelError::InvalidSamplingTime(_))
    ));
    let mut kf = b().build().unwrap();
    assert!(kf.reset(&[1.0, 2.0], &[1.0, 1.0]).is_ok());
    assert_eq!(kf.state(), &[1.0, 2.0]);
    assert!(kf.reset(&[1.0], &[1.0, 1.0]).is_err());
    assert_eq!(kf.state(), &[1.0, 2.0]);
}

// ------------------------------------------------ relinearised model, longer measurement

/// The model a relinearised test filter uses at estimate `x`: the constant-velocity model with
/// a drag term `−0.1·|v|` and an offset that depends on the estimate.
fn model_at(x: &[f64]) -> LinearModel {
    let drag = 0.1 * x[1].abs().min(5.0);
    LinearModel::new(2, 1, &[1.0, 0.1, 0.0, 1.0 - 0.1 * drag], &[0.005, 0.1], 0.1)
        .unwrap()
        .with_affine(&[0.0, 0.01 * x[0].sin()])
        .unwrap()
}

#[test]
fn relinearized_filter_predicts_with_the_model_of_its_own_estimate() {
    let build = || {
        KalmanFilter::builder(cv_model(), &C, 1)
            .process_noise(&[1e-4, 1e-3])
            .measurement_noise(&[0.01])
    };
    // the closure is asked at the estimate before each update (None: the model in force
    // stays — here on every third call)
    let calls = std::sync::Mutex::new(0_u32);
    let mut relin = build()
        .relinearized(move |x, u, dt_s| {
            assert_eq!((x.len(), u.len(), dt_s), (2, 1, 0.1));
            let mut n = calls.lock().unwrap();
            *n += 1;
            (*n % 3 != 0).then(|| model_at(x))
        })
        .build()
        .unwrap();
    // the same filter with the models set by hand from the outside
    let mut manual = build().build().unwrap();
    let mut noise = Noise::new(3);
    let (mut xr, mut xm) = ([0.0; 2], [0.0; 2]);
    for k in 1..=200_u32 {
        let y = [0.02 * f64::from(k) + 0.1 * noise.normal()];
        let u = [(f64::from(k) * 0.1).cos()];
        if k % 3 != 0 {
            manual.set_model(model_at(manual.state())).unwrap();
        }
        relin.update(&y, &u, 0.1, &mut xr).unwrap();
        manual.update(&y, &u, 0.1, &mut xm).unwrap();
        assert_eq!(xr, xm, "cycle {k}");
        assert_eq!(relin.model(), manual.model(), "cycle {k}");
    }
    // a model of other dimensions is refused and the one in force kept
    let mut odd = build()
        .relinearized(|_, _, _| Some(LinearModel::new(1, 1, &[1.0], &[1.0], 0.1).unwrap()))
        .build()
        .unwrap();
    odd.update(&[0.1], &[0.0], 0.1, &mut xr).unwrap();
    assert_eq!(odd.model(), &cv_model());
}

#[test]
fn a_longer_measurement_is_read_up_to_ny() {
    let mut long = KalmanFilter::builder(cv_model(), &C, 1)
        .measurement_len(3)
        .build()
        .unwrap();
    let mut plain = KalmanFilter::builder(cv_model(), &C, 1).build().unwrap();
    assert_eq!(long.measurement_dim(), 3);
    let (mut xl, mut xp) = ([0.0; 2], [0.0; 2]);
    // what lies past ny is ignored, even when it is not finite
    for (k, tail) in [[0.0, 0.0], [f64::NAN, 1e300], [f64::INFINITY, -7.0]]
        .iter()
        .enumerate()
    {
        let y0 = 0.1 * k as f64;
        long.update(&[y0, tail[0], tail[1]], &[0.0], 0.1, &mut xl)
            .unwrap();
        plain.update(&[y0], &[0.0], 0.1, &mut xp).unwrap();
        assert_eq!(xl, xp);
        assert_eq!(long.innovation(), plain.innovation());
    }
    // the measurement must have the declared length, and the length cover ny
    assert_eq!(
        long.update(&[0.0], &[0.0], 0.1, &mut xl),
        Err(EstimatorError::Input(InputError::DimensionMismatch {
            what: "measurement",
            expected: 3,
            got: 1
        }))
    );
    assert_eq!(xl, xp);
    assert!(matches!(
        KalmanFilter::builder(cv_model(), &[1.0, 0.0, 0.0, 1.0], 2)
            .measurement_len(1)
            .build(),
        Err(ModelError::DimensionMismatch { .. })
    ));
}

/// A filter measuring both states of the constant-velocity model (`C = I`, `ny = 2`) with a
/// full `R`, scaling only `components` under the measurement-noise remedy.
fn two_sensor_filter(components: Option<&[usize]>) -> KalmanFilter {
    let b = KalmanFilter::builder(cv_model(), &[1.0, 0.0, 0.0, 1.0], 2)
        .process_noise(&Q)
        .measurement_noise(&[0.04, 0.01, 0.01, 0.09]);
    match components {
        Some(c) => b.scaled_measurements(c),
        None => b,
    }
    .build()
    .unwrap()
}

#[test]
fn measurement_noise_scale_reaches_only_the_named_sensors() {
    let r = [0.04, 0.01, 0.01, 0.09];
    // default: every component, R ← s·R
    let mut all = two_sensor_filter(None);
    assert!(all.set_measurement_noise_scale(9.0));
    assert_eq!(all.measurement_noise_scale(), 9.0);
    for (got, nominal) in all.measurement_noise().iter().zip(r) {
        assert!((got - 9.0 * nominal).abs() < 1e-15);
    }
    // the first sensor only: D R D with D = diag(3, 1)
    let mut first = two_sensor_filter(Some(&[0]));
    assert!(first.set_measurement_noise_scale(9.0));
    let expected = [9.0 * 0.04, 3.0 * 0.01, 3.0 * 0.01, 0.09];
    for (got, want) in first.measurement_noise().iter().zip(expected) {
        assert!((got - want).abs() < 1e-15, "{got} vs {want}");
    }
    // refused values change nothing
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(!first.set_measurement_noise_scale(bad));
        assert_eq!(first.measurement_noise_scale(), 9.0);
    }
    // back to 1: the nominal R exactly
    assert!(first.set_measurement_noise_scale(1.0));
    assert_eq!(first.measurement_noise(), &r[..]);
    // the filter trusts the scaled sensor less and the other as before: after the same
    // measurements, the gain on sensor 0 fell and the estimate leans on sensor 1
    let (mut nominal, mut scaled) = (two_sensor_filter(Some(&[0])), two_sensor_filter(Some(&[0])));
    assert!(scaled.set_measurement_noise_scale(100.0));
    let mut est = [0.0; 2];
    for k in 0..200 {
        let y = [1.0 + 0.01 * k as f64, 0.1];
        nominal.update(&y, &[0.0], TS, &mut est).unwrap();
        scaled.update(&y, &[0.0], TS, &mut est).unwrap();
    }
    // gain is nx × ny row-major: K[0][0] weighs sensor 0 into the position estimate
    assert!(scaled.gain()[0] < 0.5 * nominal.gain()[0]);
    // an index beyond ny is refused at build
    let err = KalmanFilter::builder(cv_model(), &[1.0, 0.0, 0.0, 1.0], 2)
        .scaled_measurements(&[2])
        .build();
    assert!(
        matches!(err, Err(ModelError::InvalidSetting { .. })),
        "{err:?}"
    );
}
