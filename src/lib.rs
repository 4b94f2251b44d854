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
//! | module | what |
//! |---|---|
//! | [`traits`] | the plug-in points: [`Plant`](traits::Plant), [`Controller`](traits::Controller), [`StateEstimator`](traits::StateEstimator), [`Discretizer`](traits::Discretizer) (imports nothing else of the crate) |
//! | [`stats`] | the one quantile convention (linear between order statistics) |
//! | [`signal`] | the twin's output vocabulary: [`Cause`](signal::Cause), [`TwinSignal`](signal::TwinSignal) |
//! | [`discretize`] | uniform, non-uniform, quantile-fitted and composite (mixed-radix) binning |
//! | [`metrics`] | batch entropies / mutual informations and the streaming [`WindowedEntropies`](metrics::WindowedEntropies) |
//! | [`adapt`] | the [`AdaptationPolicy`](adapt::AdaptationPolicy) seam, adaptation policies (the paper's eq. 8–12, event-triggered re-identification) and the bounded, rate-limited feedback stage with alerts |
//! | [`classical`] | the classical bar: CUSUM on a standardised error, a CUSUM bank on Kalman innovations and NIS, threshold calibration |
//! | [`twin`] | channels, baseline, detection, diagnosis, the [`Twin`](twin::Twin) push API, parallel mode |
//! | `model` | linear models, matrix exponential, Riccati equation, the shared `ModelError` (feature `model`: faer) |
//! | `mpc` | linear MPC on Clarabel (feature `mpc`) |
//! | [`estimate`] | the pass-through estimator; the Kalman filter (feature `model`) |
//! | `runner` | the closed loop: plant, estimator, controller, twin channels, observers (feature `std`) |
//! | `report` | output writers: CSV time series, JSON summary pieces, SVG figure of stacked panels (feature `report`) |
//! | `study` | the Monte-Carlo study over a user plan: seed roles, shards and their merge, JSON/markdown/SVG writers (feature `study`) |
//!
//! `discretize`, `metrics`, `traits`, `twin`, `adapt` and `estimate` build without the standard library
//! (`--no-default-features`: `no_std` + `alloc`).
//!
//! # Example
//!
//! Bin a tracking error and a command, and watch the entanglement of the loop over a sliding
//! window:
//!
//! ```
//! use infotwin::discretize::Uniform;
//! use infotwin::metrics::{Estimator, WindowedEntropies};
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
//! let m = twin.metrics(Estimator::MillerMadow);
//! println!("psi = {:.3} bits, asymmetry = {:.3}, memory = {:.3}", m.psi, m.asymmetry, m.memory);
//! assert!(m.psi >= m.memory - 1e-9); // I(S,A;S') ≥ I(S;S')
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Features
//!
//! * `std` (default) — the standard library, the runner and the parallel twin; without it
//!   `discretize`, `metrics`, `traits`, `twin`, `adapt` and `estimate` are `no_std` + `alloc`.
//! * `model` — linear models and the Kalman filter (faer; no QP solver).
//! * `mpc` (default) — the linear MPC on Clarabel (implies `model`).
//! * `report` (default) — CSV, JSON and SVG output writers.
//! * `study` (default) — the Monte-Carlo study (`infotwin::study`; pulls rayon).
//! * `serde` — serialisation of baselines and detector settings.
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
mod math;
pub mod metrics;
#[cfg(feature = "model")]
pub mod model;
#[cfg(feature = "mpc")]
pub mod mpc;
#[cfg(feature = "report")]
pub mod report;
#[cfg(feature = "std")]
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
