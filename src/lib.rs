//! # infotwin — an Information Digital Twin for Model Predictive Control
//!
//! A controller's states `S`, actions `A` and next states `S'` are bound together by design:
//! the optimizer turns its inputs into an action, and the action shapes the next inputs. This
//! crate measures, in bits, how tightly they stay bound —
//!
//! * entanglement `ψ = I(S,A;S')`,
//! * asymmetry `Λψ = I(A;S') − I(S;A)`,
//! * memory `μψ = I(S;S')`,
//!
//! (equations 2–4 of *Entanglement Learning* for MPC), cheaply enough to run beside a real MPC
//! at every cycle: a push into the streaming estimator is `O(1)`, allocation-free, and exact
//! (no floating drift), with a footprint under 10 KB at 50 bins per variable and a 256-sample
//! window.
//!
//! # Module map
//!
//! The data flow, lowest module first (each imports only those above it; the whole picture,
//! the seams a user implements and where the paper's six modules live are in
//! `docs/ARCHITECTURE.md`):
//!
//! | module | what |
//! |---|---|
//! | [`traits`] | the seams: [`Plant`](traits::Plant), [`StateEstimator`](traits::StateEstimator), [`Controller`](traits::Controller), [`Discretizer`](traits::Discretizer); [`Parameter`](traits::Parameter) (with user-defined ones) |
//! | [`signal`] | what the twin tells a policy: [`Cause`](signal::Cause), [`TwinSignal`](signal::TwinSignal) |
//! | [`stats`] | the one quantile convention (linear between order statistics) |
//! | [`discretize`] | uniform, non-uniform, quantile-fitted and composite (mixed-radix) binning |
//! | [`metrics`] | batch entropies / mutual informations and the streaming [`WindowedEntropies`](metrics::WindowedEntropies) |
//! | [`twin`] | channels, baseline, detection, diagnosis (paper rules, learned open-set), the [`Twin`](twin::Twin) push API, parallel mode |
//! | [`adapt`] | adaptation policies (the paper's eq. 8–12, each on its own trigger; the cause-routed policy; event-triggered re-identification), the bounded, rate-limited feedback stage with alerts, and their ranking by impact × urgency |
//! | [`classical`] | the classical bar: CUSUM on a standardised error, a CUSUM bank on Kalman innovations and NIS, threshold calibration |
//! | [`fit`] | recordings → a fitted, verified twin: [`fit::fit`], [`FittedTwin`](fit::FittedTwin), `load_or_fit` |
//! | [`score`] | alarms → detection within a deadline, delay, cause, false alarms per hour |
//! | [`estimate`] | state estimators: pass-through; the Kalman filter (feature `model`) |
//! | `model` | linear models, discretisation, Riccati (feature `model`) |
//! | `mpc` | linear MPC on Clarabel (feature `mpc`) |
//! | `runner` | the closed loop: plant, estimator, controller, twin, feedback; a pre-cycle hook and observers (feature `std`) |
//! | `report` | output writers: CSV time series, JSON summary pieces, SVG figures, the run recorder (feature `report`) |
//! | `batch` | fleets of runs that survive a failed one (feature `std`) |
//! | `study` | the Monte-Carlo harness over a user `Plan`, with shards (feature `study`) |
//!
//! `traits`, `signal`, `stats`, `discretize`, `metrics`, `twin`, `adapt`, `classical`, `fit`,
//! `score` and `estimate` build without the standard library (`--no-default-features`:
//! `no_std` + `alloc`).
//!
//! # Example
//!
//! Bin a tracking error and a command, and watch the entanglement of the loop over a sliding
//! window:
//!
//! ```
//! use infotwin::discretize::Uniform;
//! use infotwin::metrics::{EntropyEstimator, WindowedEntropies};
//! use infotwin::traits::Discretizer;
//!
//! let mut err_bins = Uniform::new(-1.0, 1.0, 8)?;
//! let mut cmd_bins = Uniform::new(-2.0, 2.0, 8)?;
//! let mut twin = WindowedEntropies::new(8, 8, 8, 256)?;
//!
//! // a toy loop: e' = 0.9 e − 0.1 u, u = 1.5 e, with a deterministic "disturbance"
//! let mut e = 0.5_f64;
//! let mut prev: Option<(u32, u32)> = None;
//! for t in 0..1_000 {
//!     let u = 1.5 * e;
//!     let s = err_bins.discretize_scalar(e)?;
//!     let a = cmd_bins.discretize_scalar(u)?;
//!     if let Some((s0, a0)) = prev {
//!         twin.push(s0, a0, s)?; // the triple (S, A, S') completes one cycle later
//!     }
//!     prev = Some((s, a));
//!     e = 0.9 * e - 0.1 * u + 0.3 * ((t as f64) * 0.7).sin();
//! }
//! let m = twin.metrics(EntropyEstimator::MillerMadow);
//! println!("psi = {:.3} bits, asymmetry = {:.3}, memory = {:.3}", m.psi, m.asymmetry, m.memory);
//! assert!(m.psi >= m.memory - 1e-9); // I(S,A;S') ≥ I(S;S')
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Features
//!
//! * `std` (default) — the standard library, the runner, batches and the parallel twin.
//! * `model` — linear models and the Kalman filter (faer; no QP solver).
//! * `mpc` (default) — the linear MPC on Clarabel.
//! * `report` (default) — CSV, JSON and SVG output writers, the fitted-twin file.
//! * `study` (default) — the Monte-Carlo harness (rayon).
//! * `serde` — serialisation of recordings, baselines, fitted twins and settings.
//! * `cli` — the `infotwin` command-line tool for CSV logs.
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]
#![forbid(unsafe_code)]

extern crate alloc;

pub mod adapt;
#[cfg(feature = "std")]
pub mod batch;
pub mod classical;
pub mod discretize;
pub mod estimate;
pub mod fit;
#[cfg(feature = "logs")]
pub mod logs;
mod math;
pub mod metrics;
#[cfg(feature = "model")]
pub mod model;
#[cfg(feature = "mpc")]
pub mod mpc;
#[cfg(feature = "report")]
pub mod report;
mod rng;
#[cfg(feature = "std")]
pub mod runner;
pub mod score;
pub mod signal;
pub mod stats;
#[cfg(feature = "study")]
pub mod study;
pub mod traits;
pub mod twin;

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
