//! Output files of a run: `timeseries.csv`, `summary.json`, `metrics.svg`.
//!
//! The writers take plain data (no dependency on the simulation modules). Numbers are written
//! with fixed formats, so the same data always gives the same bytes.

use std::error::Error;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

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

    /// The CSV header line (without newline).
    pub fn header(&self) -> String {
        let mut h = String::from(
            "t_s,x,y,z,x_ref,y_ref,z_ref,tracking_error,ax_cmd,ay_cmd,az_cmd,w1,w2,w3,w4,wind_x,wind_y,wind_z",
        );
        for c in &self.channels {
            h.push_str(&format!(",psi_{c},asymmetry_{c},memory_{c}"));
        }
        h
    }
}

/// Writes `timeseries.csv`.
pub fn write_timeseries_csv(path: &Path, ts: &Timeseries) -> io::Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    writeln!(w, "{}", ts.header())?;
    for r in ts.rows() {
        write!(w, "{:.3}", r.t_s)?;
        for v in r.position.iter().chain(&r.reference) {
            write!(w, ",{v:.6}")?;
        }
        write!(w, ",{:.6}", r.tracking_error)?;
        for v in &r.a_cmd {
            write!(w, ",{v:.6}")?;
        }
        for v in &r.motors {
            write!(w, ",{v:.3}")?;
        }
        for v in &r.wind {
            write!(w, ",{v:.6}")?;
        }
        for t in &r.twin {
            write!(w, ",{:.6},{:.6},{:.6}", t.psi, t.asymmetry, t.memory)?;
        }
        writeln!(w)?;
    }
    w.flush()
}

/// Median and 99th percentile of a timing, µs (`null` when not measured).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub median: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
}

impl Percentiles {
    /// From samples (both `None` if there are none).
    pub fn from_samples(samples: &[f64]) -> Self {
        Self {
            median: median(samples),
            p99: percentile(samples, 99.0),
        }
    }
}

/// A twin detection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Time, s.
    pub time_s: f64,
    /// Twin channel.
    pub channel: String,
    /// Metric (`psi`, `asymmetry`, `memory`).
    pub metric: String,
    /// `up` or `down`.
    pub direction: String,
    /// Standardised deviation.
    pub z: f64,
    /// Attributed cause.
    pub cause: String,
}

/// A parameter adaptation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adaptation {
    /// Time, s.
    pub time_s: f64,
    /// Parameter name.
    pub parameter: String,
    /// Old value.
    pub from: f64,
    /// New value.
    pub to: f64,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Fault onset, s (`null` for nominal).
    pub fault_time_s: Option<f64>,
    /// Which outer controller flew.
    pub controller: String,
    /// RMS of the tracking error over the flight.
    pub rmse_tracking: f64,
    /// RMS of the tracking error from the fault on (`null` without a fault inside the flight).
    pub rmse_tracking_after_fault: Option<f64>,
    /// Largest tracking error.
    pub max_tracking_error: f64,
    /// Units of the tracking metrics.
    pub tracking_units: String,
    /// Whether the simulation diverged.
    pub diverged: bool,
    /// Time of the divergence, s.
    pub diverged_at_s: Option<f64>,
    /// Outer-controller solve failures.
    pub solver_failures: u64,
    /// MPC solve time, µs.
    pub mpc_solve_us: Percentiles,
    /// Twin update time, µs.
    pub twin_update_us: Percentiles,
    /// Twin time over controller time.
    pub twin_overhead_ratio: Option<f64>,
    /// Twin detections.
    pub detections: Vec<Detection>,
    /// Parameter adaptations.
    pub adaptations: Vec<Adaptation>,
}

/// Writes `summary.json` (pretty, with a final newline).
pub fn write_summary_json(path: &Path, summary: &Summary) -> io::Result<()> {
    let mut s = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
    s.push('\n');
    std::fs::write(path, s)
}

/// RMS, RMS from `fault_time_s` on, and maximum of the tracking error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackingStats {
    /// RMS over all rows.
    pub rmse: f64,
    /// RMS over the rows with `t ≥ fault time` (`None` without fault or rows after it).
    pub rmse_after_fault: Option<f64>,
    /// Maximum.
    pub max: f64,
}

/// Tracking statistics of the logged rows.
pub fn tracking_stats(rows: &[TimeseriesRow], fault_time_s: Option<f64>) -> TrackingStats {
    let rms = |it: &mut dyn Iterator<Item = f64>| {
        let (mut s, mut n) = (0.0, 0usize);
        for e in it {
            s += e * e;
            n += 1;
        }
        (n > 0).then(|| (s / n as f64).sqrt())
    };
    let rmse = rms(&mut rows.iter().map(|r| r.tracking_error)).unwrap_or(f64::NAN);
    let rmse_after_fault = fault_time_s.and_then(|tf| {
        rms(&mut rows
            .iter()
            .filter(|r| r.t_s >= tf - 1e-9)
            .map(|r| r.tracking_error))
    });
    let max = rows.iter().map(|r| r.tracking_error).fold(0.0, f64::max);
    TrackingStats {
        rmse,
        rmse_after_fault,
        max,
    }
}

/// Median (`None` for no samples; NaNs are ignored).
pub fn median(samples: &[f64]) -> Option<f64> {
    percentile(samples, 50.0)
}

/// The `p`-th percentile, linear interpolation between order statistics (NumPy's default);
/// `None` for no samples. NaNs are ignored.
pub fn percentile(samples: &[f64], p: f64) -> Option<f64> {
    let mut v: Vec<f64> = samples.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = (p / 100.0).clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    Some(v[lo] + (v[hi] - v[lo]) * frac)
}

/// Kind of a vertical marker in `metrics.svg`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkerKind {
    /// A twin detection.
    Detection,
    /// A parameter adaptation.
    Adaptation,
}

/// A vertical marker in `metrics.svg`.
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    /// Time, s.
    pub time_s: f64,
    /// Kind (sets the colour).
    pub kind: MarkerKind,
}

fn finite_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// Writes `metrics.svg`: the tracking error, then ψ, Λψ, μψ of each twin channel, over time,
/// with the fault time (red) and the markers (detections orange, adaptations green) as
/// vertical lines.
pub fn write_metrics_svg(
    path: &Path,
    ts: &Timeseries,
    fault_time_s: Option<f64>,
    markers: &[Marker],
) -> Result<(), Box<dyn Error>> {
    let rows = ts.rows();
    let n_panels = 1 + ts.channels().len();
    let panel_h = 260u32;
    let root = SVGBackend::new(path, (1000, panel_h * n_panels as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((n_panels, 1));
    let t_max = rows.last().map_or(1.0, |r| r.t_s).max(1e-3);
    let orange = RGBColor(230, 140, 0);
    let green = RGBColor(0, 150, 60);

    // (title, y label, series: (name, colour, values))
    type Series = (String, RGBColor, Vec<(f64, f64)>);
    let mut specs: Vec<(String, String, Vec<Series>)> = Vec::new();
    specs.push((
        "Tracking error".to_string(),
        "|p - p_ref| [m]".to_string(),
        vec![(
            "tracking error".to_string(),
            BLUE,
            rows.iter().map(|r| (r.t_s, r.tracking_error)).collect(),
        )],
    ));
    for (c, name) in ts.channels().iter().enumerate() {
        let pick = |f: fn(&TwinValues) -> f64| -> Vec<(f64, f64)> {
            rows.iter()
                .map(|r| (r.t_s, f(&r.twin[c])))
                .filter(|p| p.1.is_finite())
                .collect()
        };
        specs.push((
            format!("Twin channel {name}"),
            "bits".to_string(),
            vec![
                ("psi".to_string(), BLUE, pick(|t| t.psi)),
                ("asymmetry".to_string(), RED, pick(|t| t.asymmetry)),
                (
                    "memory".to_string(),
                    RGBColor(120, 60, 160),
                    pick(|t| t.memory),
                ),
            ],
        ));
    }

    for (panel, (title, ylabel, series)) in panels.iter().zip(specs) {
        let (y0, y1) = finite_range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1)));
        let y0 = if title.starts_with("Tracking") {
            0.0
        } else {
            y0
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..t_max, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(ylabel)
            .draw()?;
        for (name, colour, pts) in series {
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(1)))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        if let Some(tf) = fault_time_s.filter(|&tf| tf <= t_max) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(tf, y0), (tf, y1)],
                    RED.stroke_width(2),
                )))?
                .label("fault")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
        for (kind, colour, name) in [
            (MarkerKind::Detection, orange, "detection"),
            (MarkerKind::Adaptation, green, "adaptation"),
        ] {
            let mut labelled = false;
            for m in markers.iter().filter(|m| m.kind == kind) {
                let drawn = chart.draw_series(DashedLineSeries::new(
                    vec![(m.time_s, y0), (m.time_s, y1)],
                    6,
                    4,
                    colour.stroke_width(1),
                ))?;
                if !labelled {
                    drawn
                        .label(name)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
                    labelled = true;
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 99.0), Some(99.0));
        assert_eq!(Percentiles::from_samples(&[]), Percentiles::default());
    }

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
        let header = text.lines().next().unwrap();
        assert!(header.ends_with("wind_z,psi_pos,asymmetry_pos,memory_pos"));
        assert_eq!(text.lines().count(), 51);
        assert_eq!(
            text.lines().nth(1).unwrap().split(',').count(),
            header.split(',').count()
        );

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
            mpc_solve_us: Percentiles::default(),
            twin_update_us: Percentiles::default(),
            twin_overhead_ratio: None,
            detections: vec![],
            adaptations: vec![],
        };
        let js = dir.join("summary.json");
        write_summary_json(&js, &summary).unwrap();
        let back: Summary = serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
        assert_eq!(back, summary);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
        assert!(v["fault_time_s"].is_null());
        assert!(v["detections"].as_array().unwrap().is_empty());

        let svg = dir.join("metrics.svg");
        let markers = [Marker {
            time_s: 3.0,
            kind: MarkerKind::Detection,
        }];
        write_metrics_svg(&svg, &ts, Some(2.0), &markers).unwrap();
        let s = std::fs::read_to_string(&svg).unwrap();
        assert!(s.contains("<text") && s.contains("Tracking error") && s.contains("psi"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
