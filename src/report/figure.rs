use std::path::Path;

use plotters::prelude::*;

use super::{Marker, MarkerKind, Panel, ReportError};

/// Colours given to series without an explicit one, in order.
const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 0, 255),
    RGBColor(255, 0, 0),
    RGBColor(120, 60, 160),
    RGBColor(0, 150, 150),
    RGBColor(150, 90, 40),
    RGBColor(90, 90, 90),
    RGBColor(200, 0, 200),
];
const FAULT_COLOUR: RGBColor = RGBColor(255, 0, 0);
const DETECTION_COLOUR: RGBColor = RGBColor(230, 140, 0);
const ADAPTATION_COLOUR: RGBColor = RGBColor(0, 150, 60);
const CLASSICAL_COLOUR: RGBColor = RGBColor(70, 110, 160);
const EVENT_COLOUR: RGBColor = RGBColor(0, 0, 0);

/// An SVG figure: a stack of [`Panel`]s sharing one time axis, with the fault time as a red
/// vertical line and [`Marker`]s (detections orange, adaptations green, classical alarms
/// blue-grey, events black) as dashed vertical lines in every panel.
///
/// The time axis runs from `min(0, smallest finite time)` (from the smallest with
/// [`from_first_time`](Self::from_first_time)) to the largest finite time (from
/// 0 to 1 without any; at least `max(1e-3, 1e-9 |start|)` long; both ends within
/// `±f64::MAX / 4`); the fault line and markers outside it, or at a non-finite time, are not
/// drawn. Each panel has a legend in its upper right corner (unless it has nothing to list).
/// The figure is [`width`](Self::size) pixels wide and `panel_height` pixels per panel
/// (1000 × 260 by default); a figure without panels is one blank white panel.
///
/// Every series must have one value per time ([`ReportError::LengthMismatch`] otherwise,
/// before anything is written). Empty and all-NaN series give empty panels, not errors.
///
/// # Example
///
/// ```
/// use infotwin::report::{Figure, Marker, Panel, Series};
///
/// let t: Vec<f64> = (0..100).map(|k| k as f64 * 0.1).collect();
/// let e: Vec<f64> = t.iter().map(|t| if *t < 5.0 { 0.1 } else { 0.3 }).collect();
/// let psi: Vec<f64> = t.iter().map(|t| if *t < 1.0 { f64::NAN } else { 2.0 - 0.1 * t }).collect();
/// let fig = Figure::new(t)
///     .panel(Panel::new("Tracking error", "|e| [m]").series(Series::new("error", e)).y_min(0.0))
///     .panel(Panel::new("Twin", "bits").series(Series::new("psi", psi)))
///     .fault_time_s(Some(5.0))
///     .marker(Marker::detection(5.6));
///
/// let path = std::env::temp_dir().join(format!("infotwin-doc-fig-{}.svg", std::process::id()));
/// fig.write_svg(&path)?;
/// assert!(std::fs::read_to_string(&path)?.contains("Tracking error"));
/// std::fs::remove_file(&path)?;
/// # Ok::<(), infotwin::report::ReportError>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    time: Vec<f64>,
    time_label: String,
    panels: Vec<Panel>,
    fault_time_s: Option<f64>,
    markers: Vec<Marker>,
    width: u32,
    panel_height: u32,
    from_first_time: bool,
    legend_left: bool,
}

impl Figure {
    /// Default width, pixels.
    pub const DEFAULT_WIDTH: u32 = 1000;
    /// Default height of one panel, pixels.
    pub const DEFAULT_PANEL_HEIGHT: u32 = 260;
    /// Smallest width, pixels ([`size`](Self::size) clamps to it).
    pub const MIN_WIDTH: u32 = 200;
    /// Smallest panel height, pixels ([`size`](Self::size) clamps to it).
    pub const MIN_PANEL_HEIGHT: u32 = 120;
    /// Largest width, pixels ([`size`](Self::size) clamps to it: the back end draws dashed
    /// markers dash by dash, so a figure billions of pixels tall never finishes).
    pub const MAX_WIDTH: u32 = 16_384;
    /// Largest panel height, pixels ([`size`](Self::size) clamps to it).
    pub const MAX_PANEL_HEIGHT: u32 = 16_384;

    /// A figure over the times `time` (s), without panels; time axis label `t [s]`.
    pub fn new(time: Vec<f64>) -> Self {
        Self {
            time,
            time_label: "t [s]".to_string(),
            panels: Vec::new(),
            fault_time_s: None,
            markers: Vec::new(),
            width: Self::DEFAULT_WIDTH,
            panel_height: Self::DEFAULT_PANEL_HEIGHT,
            from_first_time: false,
            legend_left: false,
        }
    }

    /// Starts the time axis at the smallest finite time instead of `min(0, …)` (for a log
    /// whose clock starts long after 0).
    pub fn from_first_time(mut self) -> Self {
        self.from_first_time = true;
        self
    }

    /// Puts each panel's legend in its upper left corner instead of the upper right (when the
    /// end of the record matters most).
    pub fn legend_left(mut self) -> Self {
        self.legend_left = true;
        self
    }

    /// Sets the time axis label (shown under every panel).
    pub fn time_label(mut self, label: impl Into<String>) -> Self {
        self.time_label = label.into();
        self
    }

    /// Adds a panel below the others.
    pub fn panel(mut self, panel: Panel) -> Self {
        self.panels.push(panel);
        self
    }

    /// Sets (or, with `None`, clears) the fault time, s.
    pub fn fault_time_s(mut self, fault_time_s: Option<f64>) -> Self {
        self.fault_time_s = fault_time_s;
        self
    }

    /// Adds a marker.
    pub fn marker(mut self, marker: Marker) -> Self {
        self.markers.push(marker);
        self
    }

    /// Adds markers.
    pub fn markers(mut self, markers: impl IntoIterator<Item = Marker>) -> Self {
        self.markers.extend(markers);
        self
    }

    /// Sets the width and the height of one panel, pixels (clamped to
    /// [`MIN_WIDTH`](Self::MIN_WIDTH)`..=`[`MAX_WIDTH`](Self::MAX_WIDTH) and
    /// [`MIN_PANEL_HEIGHT`](Self::MIN_PANEL_HEIGHT)`..=`[`MAX_PANEL_HEIGHT`](Self::MAX_PANEL_HEIGHT)).
    pub fn size(mut self, width: u32, panel_height: u32) -> Self {
        self.width = width.clamp(Self::MIN_WIDTH, Self::MAX_WIDTH);
        self.panel_height = panel_height.clamp(Self::MIN_PANEL_HEIGHT, Self::MAX_PANEL_HEIGHT);
        self
    }

    /// The times, s.
    pub fn times(&self) -> &[f64] {
        &self.time
    }

    /// The panels, top to bottom.
    pub fn panels(&self) -> &[Panel] {
        &self.panels
    }

    /// Checks that every series has one value per time.
    pub fn validate(&self) -> Result<(), ReportError> {
        for p in &self.panels {
            for s in &p.series {
                if s.values.len() != self.time.len() {
                    return Err(ReportError::LengthMismatch {
                        what: format!("series '{}' of panel '{}'", s.name, p.title),
                        expected: self.time.len(),
                        found: s.values.len(),
                    });
                }
            }
        }
        Ok(())
    }

    /// Writes the figure as SVG to `path` (created or truncated).
    pub fn write_svg(&self, path: impl AsRef<Path>) -> Result<(), ReportError> {
        let svg = self.render_svg()?;
        std::fs::write(path, svg)?;
        Ok(())
    }

    /// The figure as an SVG document.
    pub fn render_svg(&self) -> Result<String, ReportError> {
        self.validate()?;
        let mut buf = String::new();
        {
            let n_panels = self.panels.len().max(1);
            let height = self.panel_height.saturating_mul(n_panels as u32);
            let root = SVGBackend::with_string(&mut buf, (self.width, height)).into_drawing_area();
            root.fill(&WHITE).map_err(ReportError::plot)?;
            let areas = root.split_evenly((n_panels, 1));
            for (i, (area, panel)) in areas.iter().zip(&self.panels).enumerate() {
                self.draw_panel(area, panel).map_err(|e| match e {
                    ReportError::Plot(source) => {
                        ReportError::Plot(format!("panel {i} ('{}'): {source}", panel.title).into())
                    }
                    other => other,
                })?;
            }
            root.present().map_err(ReportError::plot)?;
        }
        Ok(buf)
    }

    /// The time axis range.
    fn time_range(&self) -> (f64, f64) {
        let finite = || self.time.iter().copied().filter(|t| t.is_finite());
        let t0 = finite().fold(
            if self.from_first_time {
                f64::INFINITY
            } else {
                0.0
            },
            f64::min,
        );
        let t0 = if t0.is_finite() { t0 } else { 0.0 };
        let t1 = finite().fold(f64::NEG_INFINITY, f64::max);
        let t1 = if t1.is_finite() { t1 } else { 1.0 };
        let (t0, t1) = (t0.max(-RANGE_LIMIT), t1.min(RANGE_LIMIT));
        (t0, t1.max(t0 + min_pad(t0)))
    }

    fn draw_panel(
        &self,
        area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
        panel: &Panel,
    ) -> Result<(), ReportError> {
        let (t0, t1) = self.time_range();
        let (mut y0, mut y1) =
            finite_range(panel.series.iter().flat_map(|s| s.values.iter().copied()));
        if let Some(lo) = panel.y_min.filter(|v| v.is_finite()) {
            // clamped like the data, so that the axis length stays finite
            y0 = lo.clamp(-RANGE_LIMIT, RANGE_LIMIT);
            if y1 <= y0 {
                y1 = y0 + min_pad(y0).max(1.0);
            }
        }
        let mut chart = ChartBuilder::on(area)
            .caption(panel.title.as_str(), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, y0..y1)
            .map_err(ReportError::plot)?;
        chart
            .configure_mesh()
            .x_desc(self.time_label.as_str())
            .y_desc(panel.y_label.as_str())
            .draw()
            .map_err(ReportError::plot)?;

        for (k, series) in panel.series.iter().enumerate() {
            let colour = series
                .colour
                .map_or(PALETTE[k % PALETTE.len()], |[r, g, b]| RGBColor(r, g, b));
            let mut segments = segments(&self.time, &series.values);
            // a value outside the axis (below `y_min`, or beyond `RANGE_LIMIT`) is drawn at
            // its edge: far outside, the back end's pixel arithmetic overflows
            for p in segments.iter_mut().flatten() {
                p.1 = p.1.clamp(y0, y1);
            }
            if segments.is_empty() {
                segments.push(Vec::new()); // keeps the legend entry
            }
            for (j, seg) in segments.into_iter().enumerate() {
                let drawn = chart
                    .draw_series(LineSeries::new(seg, colour.stroke_width(1)))
                    .map_err(ReportError::plot)?;
                if j == 0 {
                    drawn
                        .label(series.name.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
                }
            }
        }

        // a legend box only when it has an entry
        let mut legend = !panel.series.is_empty();
        let in_range = |t: f64| t.is_finite() && t >= t0 && t <= t1;
        if let Some(tf) = self.fault_time_s.filter(|&tf| in_range(tf)) {
            legend = true;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(tf, y0), (tf, y1)],
                    FAULT_COLOUR.stroke_width(2),
                )))
                .map_err(ReportError::plot)?
                .label("fault")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], FAULT_COLOUR.stroke_width(2))
                });
        }
        for (kind, colour, name) in [
            (MarkerKind::Detection, DETECTION_COLOUR, "detection"),
            (MarkerKind::Adaptation, ADAPTATION_COLOUR, "adaptation"),
            (MarkerKind::Classical, CLASSICAL_COLOUR, "classical alarm"),
            (MarkerKind::Event, EVENT_COLOUR, "event"),
        ] {
            let mut labelled = false;
            for m in self
                .markers
                .iter()
                .filter(|m| m.kind == kind && in_range(m.time_s))
            {
                let drawn = chart
                    .draw_series(DashedLineSeries::new(
                        vec![(m.time_s, y0), (m.time_s, y1)],
                        6,
                        4,
                        colour.stroke_width(1),
                    ))
                    .map_err(ReportError::plot)?;
                if !labelled {
                    legend = true;
                    drawn
                        .label(name)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
                    labelled = true;
                }
            }
        }
        if legend {
            chart
                .configure_series_labels()
                .position(if self.legend_left {
                    SeriesLabelPosition::UpperLeft
                } else {
                    SeriesLabelPosition::UpperRight
                })
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(ReportError::plot)?;
        }
        Ok(())
    }
}

/// The runs of consecutive points with a finite time and value.
fn segments(time: &[f64], values: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current = Vec::new();
    for (&t, &v) in time.iter().zip(values) {
        if t.is_finite() && v.is_finite() {
            current.push((t, v));
        } else if !current.is_empty() {
            out.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

/// Axis ranges are clamped to `±RANGE_LIMIT`, so that their length stays finite (the axis
/// code does not terminate on an infinite length).
const RANGE_LIMIT: f64 = f64::MAX / 4.0;

/// The range of the finite values, padded by 5 % (at least [`min_pad`]); `0..1` without any.
///
/// Values beyond [`RANGE_LIMIT`] are clamped to it, so that the padded range stays finite.
fn finite_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    const LIMIT: f64 = RANGE_LIMIT;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let (lo, hi) = (lo.clamp(-LIMIT, LIMIT), hi.clamp(-LIMIT, LIMIT));
    let pad = ((hi - lo) * 0.05).max(min_pad(lo.abs().max(hi.abs())));
    (lo - pad, hi + pad)
}

/// The smallest padding of an axis end at `x`: `1e-3`, or `1e-9 |x|` where that is more (so
/// that the padding is not lost to rounding).
fn min_pad(x: f64) -> f64 {
    (x.abs() * 1e-9).max(1e-3)
}
