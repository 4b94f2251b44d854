//! Output files of a run: `timeseries.csv`, `summary.json`, `metrics.svg`.
//!
//! A thin UAV layer over [`infotwin::report`]: the typed rows and their column layout, the
//! UAV's `summary.json` struct, and the choice of panels in `metrics.svg`. The writers take
//! plain data (no dependency on the simulation modules); the library writes numbers with
//! fixed formats, so the same data always gives the same bytes.

use std::path::Path;

use infotwin::report::{Figure, Panel, ReportError, Series, TimeSeries, TrackingStats};

pub use infotwin::report::Marker;

/// The three twin metrics of one channel at one time, bits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwinValues {
    /// Entanglement `ψ = I(S,A;S')`.
    pub psi: f64,
    /// Asymmetry `Λψ = I(A;S') − I(S;A)`.
    pub asymmetry: f64,
    /// Memory `μψ = I(S;S')`.
    pub memory: f64,
}

impl TwinValues {
    /// All NaN (not yet available, e.g. before the window fills).
    pub const NAN: Self = Self {
        psi: f64::NAN,
        asymmetry: f64::NAN,
        memory: f64::NAN,
    };
}

/// One row of `timeseries.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeseriesRow {
    /// Time, s.
    pub t_s: f64,
    /// True position, m.
    pub position: [f64; 3],
    /// Reference position, m.
    pub reference: [f64; 3],
    /// `|position − reference|`, m.
    pub tracking_error: f64,
    /// Commanded acceleration, m/s².
    pub a_cmd: [f64; 3],
    /// Motor speeds, rad/s.
    pub motors: [f64; 4],
    /// Wind velocity, m/s.
    pub wind: [f64; 3],
    /// Twin metrics, one entry per channel (in the order of [`Timeseries::channels`]).
    pub twin: Vec<TwinValues>,
}

/// The plant columns of `timeseries.csv`, before the twin columns.
const PLANT_COLUMNS: [&str; 18] = [
    "t_s",
    "x",
    "y",
    "z",
    "x_ref",
    "y_ref",
    "z_ref",
    "tracking_error",
    "ax_cmd",
    "ay_cmd",
    "az_cmd",
    "w1",
    "w2",
    "w3",
    "w4",
    "wind_x",
    "wind_y",
    "wind_z",
];

/// Columns written with 3 decimals (time in s, motor speeds in rad/s); the others get 6.
const THREE_DECIMALS: [&str; 5] = ["t_s", "w1", "w2", "w3", "w4"];

/// The twin metrics per channel, in column order.
const TWIN_METRICS: [&str; 3] = ["psi", "asymmetry", "memory"];

/// The logged time series with its twin channel names.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Timeseries {
    channels: Vec<String>,
    rows: Vec<TimeseriesRow>,
}

impl Timeseries {
    /// An empty log for the given twin channels.
    pub fn new(channels: Vec<String>) -> Self {
        Self {
            channels,
            rows: Vec::new(),
        }
    }

    /// Twin channel names.
    pub fn channels(&self) -> &[String] {
        &self.channels
    }

    /// The rows.
    pub fn rows(&self) -> &[TimeseriesRow] {
        &self.rows
    }

    /// Appends a row. Missing twin entries are filled with NaN, extra ones dropped.
    pub fn push(&mut self, mut row: TimeseriesRow) {
        row.twin.resize(self.channels.len(), TwinValues::NAN);
        self.rows.push(row);
    }

    /// The CSV column names: the plant columns, then `psi_NAME, asymmetry_NAME, memory_NAME`
    /// for each twin channel.
    pub fn columns(&self) -> Vec<String> {
        let mut c: Vec<String> = PLANT_COLUMNS.iter().map(|s| s.to_string()).collect();
        for name in &self.channels {
            c.extend(TWIN_METRICS.iter().map(|m| format!("{m}_{name}")));
        }
        c
    }

    /// The log as the library's generic [`TimeSeries`] (the layout of `timeseries.csv`).
    pub fn to_log(&self) -> Result<TimeSeries, ReportError> {
        let mut log = TimeSeries::new(self.columns());
        for c in THREE_DECIMALS {
            log = log.with_decimals(c, 3)?;
        }
        for r in &self.rows {
            let mut v = Vec::with_capacity(log.columns().len());
            v.push(r.t_s);
            v.extend(r.position.iter().chain(&r.reference));
            v.push(r.tracking_error);
            v.extend(r.a_cmd.iter().chain(&r.motors).chain(&r.wind));
            for t in &r.twin {
                v.extend([t.psi, t.asymmetry, t.memory]);
            }
            log.push(v)?;
        }
        Ok(log)
    }
}

/// Writes `timeseries.csv`.
pub fn write_timeseries_csv(path: &Path, ts: &Timeseries) -> Result<(), ReportError> {
    ts.to_log()?.write_csv(path)
}

/// `summary.json`: the library's common schema.
pub type Summary = infotwin::report::RunSummary;

/// Tracking statistics of the logged rows.
pub fn tracking_stats(rows: &[TimeseriesRow], fault_time_s: Option<f64>) -> TrackingStats {
    TrackingStats::from_pairs(rows.iter().map(|r| (r.t_s, r.tracking_error)), fault_time_s)
}

/// `metrics.svg`: the tracking error, then ψ, Λψ, μψ of each twin channel, over time, with
/// the fault time and the markers.
pub fn metrics_figure(ts: &Timeseries, fault_time_s: Option<f64>, markers: &[Marker]) -> Figure {
    let rows = ts.rows();
    let mut fig = Figure::new(rows.iter().map(|r| r.t_s).collect())
        .panel(
            Panel::new("Tracking error", "|p - p_ref| [m]")
                .series(Series::new(
                    "tracking error",
                    rows.iter().map(|r| r.tracking_error).collect(),
                ))
                .y_min(0.0),
        )
        .fault_time_s(fault_time_s)
        .markers(markers.iter().copied());
    for (c, name) in ts.channels().iter().enumerate() {
        let pick = |f: fn(&TwinValues) -> f64| rows.iter().map(|r| f(&r.twin[c])).collect();
        fig = fig.panel(
            Panel::new(format!("Twin channel {name}"), "bits")
                .series(Series::new("psi", pick(|t| t.psi)))
                .series(Series::new("asymmetry", pick(|t| t.asymmetry)))
                .series(Series::new("memory", pick(|t| t.memory))),
        );
    }
    fig
}

/// Writes `metrics.svg` (see [`metrics_figure`]): fault time red, detections orange,
/// adaptations green.
pub fn write_metrics_svg(
    path: &Path,
    ts: &Timeseries,
    fault_time_s: Option<f64>,
    markers: &[Marker],
) -> Result<(), ReportError> {
    metrics_figure(ts, fault_time_s, markers).write_svg(path)
}

/// Logs one cycle from the vehicle's position, motor speeds and wind and the reference
/// position at its start; returns the tracking error.
pub fn push_cycle(
    log: &mut Timeseries,
    t_s: f64,
    (position, motors, wind, reference): ([f64; 3], [f64; 4], [f64; 3], [f64; 3]),
    cycle: &infotwin::runner::Cycle<'_>,
    channels: usize,
) -> f64 {
    let tracking_error = crate::plant::norm(&crate::plant::sub(&position, &reference));
    let mut a_cmd = [0.0; 3];
    a_cmd.copy_from_slice(cycle.action);
    // parallel mode: the metrics live on the twin's thread
    let twin = (0..channels)
        .map(|i| {
            cycle.twin.get(i).map_or(TwinValues::NAN, |m| TwinValues {
                psi: m.psi,
                asymmetry: m.asymmetry,
                memory: m.memory,
            })
        })
        .collect();
    log.push(TimeseriesRow {
        t_s,
        position,
        reference,
        tracking_error,
        a_cmd,
        motors,
        wind,
        twin,
    });
    tracking_error
}

#[cfg(test)]
mod tests {
    use super::*;
    use infotwin::report::Percentiles;

    fn row(t: f64, e: f64) -> TimeseriesRow {
        TimeseriesRow {
            t_s: t,
            position: [e, 0.0, 2.0],
            reference: [0.0, 0.0, 2.0],
            tracking_error: e,
            a_cmd: [0.0; 3],
            motors: [469.0; 4],
            wind: [0.0; 3],
            twin: vec![TwinValues {
                psi: 1.0 + t,
                asymmetry: -0.1,
                memory: 0.5,
            }],
        }
    }

    #[test]
    fn files_are_written() {
        let dir = std::env::temp_dir().join(format!("uav-output-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut ts = Timeseries::new(vec!["pos".to_string()]);
        for i in 0..50 {
            let t = i as f64 * 0.1;
            ts.push(row(t, if t >= 2.0 { 0.2 } else { 0.1 }));
        }
        let st = tracking_stats(ts.rows(), Some(2.0));
        assert!((st.rmse_after_fault.unwrap() - 0.2).abs() < 1e-12);
        assert!((st.max - 0.2).abs() < 1e-12);
        let csv = dir.join("timeseries.csv");
        write_timeseries_csv(&csv, &ts).unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap();
        assert!(header.starts_with("t_s,x,y,z,x_ref,y_ref,z_ref,tracking_error,ax_cmd,"));
        assert!(header.ends_with("wind_z,psi_pos,asymmetry_pos,memory_pos"));
        assert_eq!(text.lines().count(), 51);
        let first = lines.next().unwrap();
        assert_eq!(first.split(',').count(), header.split(',').count());
        assert!(first.starts_with("0.000,0.100000,0.000000,2.000000,"));
        assert!(first.contains(",469.000,469.000,469.000,469.000,"));

        let summary = Summary {
            scenario: "nominal".into(),
            seed: 1,
            duration_s: 5.0,
            fault_time_s: None,
            controller: "test".into(),
            rmse_tracking: st.rmse,
            rmse_tracking_after_fault: None,
            max_tracking_error: st.max,
            tracking_units: "m".into(),
            diverged: false,
            diverged_at_s: None,
            solver_failures: 0,
            rejected_measurements: 0,
            twin_stopped_at_s: None,
            twin_stop_reason: None,
            mpc_solve_us: Percentiles::default(),
            twin_update_us: Percentiles::default(),
            feedback_update_us: Percentiles::default(),
            twin_overhead_ratio: None,
            twin_cost: None,
            detections: vec![],
            adaptations: vec![],
            alerts: vec![],
            dropped_twin_samples: 0,
            warnings: vec![],
        };
        let js = dir.join("summary.json");
        infotwin::report::write_json(&js, &summary).unwrap();
        let back: Summary = serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
        assert_eq!(back, summary);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
        assert!(v["fault_time_s"].is_null());
        assert!(v["detections"].as_array().unwrap().is_empty());

        let svg = dir.join("metrics.svg");
        write_metrics_svg(&svg, &ts, Some(2.0), &[Marker::detection(3.0)]).unwrap();
        let s = std::fs::read_to_string(&svg).unwrap();
        assert!(s.contains("<text") && s.contains("Tracking error") && s.contains("psi"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
