/// A named line in a [`Panel`](super::Panel): one value per entry of the figure's time
/// vector.
///
/// Non-finite values (NaN, ±∞) are gaps: the line is broken there. Without an explicit
/// [`colour`](Self::colour) the series takes the panel's next palette colour (blue, red,
/// purple, teal, brown, grey, magenta, then again from blue).
///
/// ```
/// use infotwin::report::Series;
///
/// let s = Series::new("psi", vec![0.5, f64::NAN, 0.7]).colour([0, 0, 255]);
/// assert_eq!(s.name(), "psi");
/// assert_eq!(s.values().len(), 3);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub(crate) name: String,
    pub(crate) values: Vec<f64>,
    pub(crate) colour: Option<[u8; 3]>,
}

impl Series {
    /// A series named `name` (its legend entry) with the palette colour.
    pub fn new(name: impl Into<String>, values: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            values,
            colour: None,
        }
    }

    /// Draws the series in the colour `[r, g, b]`.
    pub fn colour(mut self, rgb: [u8; 3]) -> Self {
        self.colour = Some(rgb);
        self
    }

    /// The legend entry.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The values.
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}
