//! The three output files: `timeseries.csv`, `summary.json` (the library's
//! [`RunSummary`](infotwin::report::RunSummary)) and `metrics.svg`.

use infotwin::report::{Figure, Marker, Panel, ReportError, Series, TimeSeries};

/// Columns before the twin's.
pub const COLUMNS: [&str; 7] = ["t_s", "ca", "t", "t_sp", "ca_ref", "tc", "tracking_error"];

/// The time series of a run: the columns above, then `psi_<ch>`, `asymmetry_<ch>`,
/// `memory_<ch>` per twin channel (NaN where the twin is off or its metrics live on its own
/// thread).
pub fn timeseries(channels: &[String]) -> Result<TimeSeries, ReportError> {
    let mut cols: Vec<String> = COLUMNS.iter().map(|c| c.to_string()).collect();
    for ch in channels {
        for m in ["psi", "asymmetry", "memory"] {
            cols.push(format!("{m}_{ch}"));
        }
    }
    TimeSeries::new(cols).with_decimals("t_s", 1)
}

/// `metrics.svg`: the tracking error, the temperature and its set point, the coolant, then
/// ψ, Λψ, μψ of each channel; time in minutes.
pub fn write_metrics_svg(
    path: &std::path::Path,
    log: &TimeSeries,
    channels: &[String],
    fault_time_s: Option<f64>,
    markers: &[Marker],
) -> Result<(), ReportError> {
    let col = |name: &str| log.column(name).unwrap_or_default();
    let minutes = |v: Vec<f64>| v.into_iter().map(|t| t / 60.0).collect::<Vec<_>>();
    let mut fig = Figure::new(minutes(col("t_s")))
        .time_label("time [min]")
        .fault_time_s(fault_time_s.map(|t| t / 60.0))
        .markers(markers.iter().map(|m| Marker {
            time_s: m.time_s / 60.0,
            ..*m
        }))
        .panel(
            Panel::new("Tracking error", "|T - T_sp| [K]")
                .series(Series::new("tracking error", col("tracking_error")))
                .y_min(0.0),
        )
        .panel(
            Panel::new("Reactor temperature", "K")
                .series(Series::new("T", col("t")))
                .series(Series::new("T_sp", col("t_sp"))),
        )
        .panel(Panel::new("Coolant temperature", "K").series(Series::new("T_c", col("tc"))));
    for ch in channels {
        fig = fig.panel(
            Panel::new(format!("Twin channel {ch}"), "bits")
                .series(Series::new("psi", col(&format!("psi_{ch}"))))
                .series(Series::new("asymmetry", col(&format!("asymmetry_{ch}"))))
                .series(Series::new("memory", col(&format!("memory_{ch}")))),
        );
    }
    fig.write_svg(path)
}

/// Logs one cycle from the state `(C_A, T)`, the set point and the concentration's
/// feed-forward at its start; returns the tracking error `|T − T_sp|`.
pub fn push_cycle(
    log: &mut TimeSeries,
    t: f64,
    (x, t_sp, ca_ref): ([f64; 2], f64, f64),
    cycle: &infotwin::runner::Cycle<'_>,
    channels: usize,
) -> Result<f64, ReportError> {
    let err = (x[1] - t_sp).abs();
    let mut row = vec![t, x[0], x[1], t_sp, ca_ref, cycle.action[0], err];
    for i in 0..channels {
        match cycle.twin.get(i) {
            Some(m) => row.extend([m.psi, m.asymmetry, m.memory]),
            None => row.extend([f64::NAN; 3]),
        }
    }
    log.push(row)?;
    Ok(err)
}
