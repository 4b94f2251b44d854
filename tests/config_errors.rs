//! Configuration errors name the field, the rejected value and the allowed range.

use infotwin::adapt::{BoundedParameter, FeedbackSettings, PaperPolicy, PaperSettings};
use infotwin::discretize::{NonUniform, Uniform};
use infotwin::estimate::KalmanFilter;
use infotwin::metrics::{WindowedEntropies, MAX_WINDOW};
use infotwin::mpc::{LinearModel, LinearMpc, MAX_HORIZON};
use infotwin::traits::{Parameter, ParameterSpec};
use infotwin::twin::{BaselineLearner, ChannelLayout, ChannelSpec, TwinChannel, MAX_LAG};

/// The message of `e` contains every needle.
fn says(e: impl std::fmt::Display, needles: &[&str]) {
    let msg = e.to_string();
    for n in needles {
        assert!(msg.contains(n), "'{n}' not in: {msg}");
    }
}

#[test]
fn discretizer_errors() {
    says(
        Uniform::new(0.0, 1.0, 0).unwrap_err(),
        &["bins = 0", "at least 1"],
    );
    says(
        Uniform::new(2.0, 1.0, 4).unwrap_err(),
        &["[lo, hi] = [2.0, 1.0]", "lo < hi", "finite"],
    );
    says(
        Uniform::new(-f64::MAX, f64::MAX, 4).unwrap_err(),
        &["hi - lo finite"],
    );
    says(
        NonUniform::new(&[0.0, 2.0, 1.0]).unwrap_err(),
        &["edges[2] = 1.0", "strictly increasing"],
    );
    says(
        NonUniform::new(&[0.0]).unwrap_err(),
        &["edges: 1 given", "at least 2"],
    );
    says(
        NonUniform::from_quantiles(&[3.0, 3.0], 4).unwrap_err(),
        &["constant (3.0)", "at least 2 distinct"],
    );
}

#[test]
fn estimator_errors() {
    says(
        WindowedEntropies::new(4, 4, 4, 0).unwrap_err(),
        &["window = 0", &format!("1..={MAX_WINDOW}")],
    );
    says(
        WindowedEntropies::new(4, 4, 4, MAX_WINDOW + 1).unwrap_err(),
        &[
            &format!("window = {}", MAX_WINDOW + 1),
            &format!("1..={MAX_WINDOW}"),
        ],
    );
    says(
        WindowedEntropies::new(4, 0, 4, 10).unwrap_err(),
        &["alphabet size of A = 0", "at least 1"],
    );
    says(
        WindowedEntropies::new(1 << 24, 1 << 24, 1 << 20, 100).unwrap_err(),
        &["16777216x16777216x1048576", "at most 2^"],
    );
    says(
        WindowedEntropies::new(u32::MAX, 1, 1, 100).unwrap_err(),
        &["alphabet size of S = 4294967295", "at most 16777216"],
    );
}

#[test]
fn twin_errors() {
    let spec = |lag, window| ChannelSpec {
        name: "z".into(),
        s_features: vec![0],
        a_features: vec![0],
        lag,
        window,
        estimator: Default::default(),
    };
    let e = vec![vec![0.0, 1.0]];
    says(
        TwinChannel::from_edges(spec(0, 10), e.clone(), e.clone()).unwrap_err(),
        &["'z'", "lag = 0", &format!("1..={MAX_LAG}")],
    );
    says(
        TwinChannel::from_edges(spec(MAX_LAG + 1, 10), e.clone(), e.clone()).unwrap_err(),
        &[&format!("lag = {}", MAX_LAG + 1), &format!("1..={MAX_LAG}")],
    );
    says(
        TwinChannel::from_edges(spec(1, 0), e.clone(), e.clone()).unwrap_err(),
        &["'z'", "window = 0"],
    );
    says(
        TwinChannel::from_edges(spec(1, 10), vec![vec![1.0, 0.0]], e).unwrap_err(),
        &["'z'", "edges[1] = 0.0"],
    );
    let layout = ChannelLayout {
        name: "z".into(),
        lag: 1,
        window: 0,
        n_s: 3,
        n_a: 3,
        s_edges: vec![],
        a_edges: vec![],
    };
    says(
        layout.validate().unwrap_err(),
        &["'z'", "window = 0", ">= 1"],
    );
    let learner = BaselineLearner::new(vec![layout], 0.01);
    says(learner.finish(-1.0).unwrap_err(), &["alpha = -1", "> 0"]);
    let ok = ChannelLayout {
        name: "z".into(),
        lag: 1,
        window: 5,
        n_s: 3,
        n_a: 2,
        s_edges: vec![],
        a_edges: vec![],
    };
    let mut learner = BaselineLearner::new(vec![ok], 0.01);
    says(
        learner
            .observe(0, Some((0, 2, 0)), &Default::default())
            .unwrap_err(),
        &["'z'", "a = 2", "< 2"],
    );
}

#[test]
fn adaptation_errors() {
    let spec = ParameterSpec {
        parameter: Parameter::PredictionHorizon,
        nominal: 40.0,
        min: 10.0,
        max: 30.0,
        max_rate_per_s: 1.0,
    };
    says(
        BoundedParameter::new(spec).unwrap_err(),
        &[
            "prediction_horizon",
            "10 <= 40 <= 30",
            "min <= nominal <= max",
        ],
    );
    says(
        BoundedParameter::new(ParameterSpec {
            nominal: 20.0,
            max_rate_per_s: 0.0,
            ..spec
        })
        .unwrap_err(),
        &["max_rate_per_s = 0", "> 0"],
    );
    says(
        FeedbackSettings {
            hold_s: -1.0,
            ..FeedbackSettings::default()
        }
        .validate()
        .unwrap_err(),
        &["hold_s", "-1", ">= 0"],
    );
    says(
        PaperPolicy::new(PaperSettings {
            beta: f64::NAN,
            ..PaperSettings::default()
        })
        .unwrap_err(),
        &["beta", "NaN", "finite"],
    );
}

#[test]
fn model_controller_and_filter_errors() {
    says(
        LinearModel::new(1, 1, &[1.0], &[1.0], -0.1).unwrap_err(),
        &["sampling time = -0.1", "> 0"],
    );
    says(
        LinearModel::new(0, 1, &[], &[], 0.1).unwrap_err(),
        &["nx = 0", "at least 1"],
    );
    says(
        LinearModel::new(1, 1, &[f64::NAN], &[1.0], 0.1).unwrap_err(),
        &["A[0]", "finite"],
    );
    let m = LinearModel::new(1, 1, &[1.0], &[1.0], 0.1).unwrap();
    says(
        LinearMpc::builder(m.clone())
            .horizon(0)
            .input_bounds(&[-1.0], &[1.0])
            .build()
            .unwrap_err(),
        &["horizon = 0", &format!("1..={MAX_HORIZON}")],
    );
    says(
        LinearMpc::builder(m.clone())
            .input_bounds(&[2.0], &[1.0])
            .build()
            .unwrap_err(),
        &["input bounds[0] = [2, 1]", "lower <= upper"],
    );
    says(
        LinearMpc::builder(m.clone())
            .input_bounds(&[-1.0], &[1.0])
            .solver_tolerance(2.0)
            .build()
            .unwrap_err(),
        &["solver_tolerance = 2", "(0, 1)"],
    );
    says(
        KalmanFilter::builder(m.clone(), &[1.0], 1)
            .noise_scale(0.0)
            .build()
            .unwrap_err(),
        &["noise scale = 0", "> 0"],
    );
    says(
        KalmanFilter::builder(m, &[1.0], 0).build().unwrap_err(),
        &["ny = 0", "at least 1"],
    );
}
