use super::Series;

/// One panel of a [`Figure`](super::Figure): a title, a y-axis label and named series over
/// the figure's shared time axis.
///
/// The y range covers the finite values of all series, padded by 5 % of their spread at
/// each end (at least `1e-3`, or `1e-9` of the largest magnitude if that is more); `0..1`
/// when there is no finite value. [`y_min`](Self::y_min) pins its lower end.
///
/// ```
/// use infotwin::report::{Panel, Series};
///
/// let p = Panel::new("Tracking error", "|e| [m]")
///     .series(Series::new("tracking error", vec![0.1, 0.2]))
///     .y_min(0.0);
/// assert_eq!(p.title(), "Tracking error");
/// assert_eq!(p.series_list().len(), 1);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    pub(crate) title: String,
    pub(crate) y_label: String,
    pub(crate) series: Vec<Series>,
    pub(crate) y_min: Option<f64>,
}

impl Panel {
    /// An empty panel.
    pub fn new(title: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            y_min: None,
        }
    }

    /// Adds a series (drawn in the order added; legend likewise).
    pub fn series(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }

    /// Fixes the lower end of the y axis (e.g. `0` for a magnitude). Ignored if not finite,
    /// clamped to `±f64::MAX / 4` like the data; values below it are drawn at it. If no value
    /// lies above it, the upper end becomes `y_min + 1` (or more for a huge `y_min`).
    pub fn y_min(mut self, y_min: f64) -> Self {
        self.y_min = Some(y_min);
        self
    }

    /// The title.
    pub fn title(&self) -> &str {
        &self.title
    }

    /// The y-axis label.
    pub fn y_label(&self) -> &str {
        &self.y_label
    }

    /// The series, in drawing order.
    pub fn series_list(&self) -> &[Series] {
        &self.series
    }
}
