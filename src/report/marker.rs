use super::{AdaptationRecord, DetectionRecord};

/// Kind of a vertical [`Marker`] in a [`Figure`](super::Figure) (sets its colour and legend
/// entry).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum MarkerKind {
    /// A twin detection (orange, dashed, legend `detection`).
    Detection,
    /// A parameter adaptation (green, dashed, legend `adaptation`).
    Adaptation,
    /// An alarm of a classical monitor (blue-grey, dashed, legend `classical alarm`).
    Classical,
    /// A labelled event of a log (black, dashed, legend `event`).
    Event,
}

/// A vertical marker line in every panel of a [`Figure`](super::Figure).
///
/// ```
/// use infotwin::report::{AdaptationRecord, Marker, MarkerKind};
///
/// let a = AdaptationRecord { time_s: 22.0, parameter: "q_scale".into(), from: 1.0, to: 2.0 };
/// assert_eq!(Marker::from(&a), Marker { time_s: 22.0, kind: MarkerKind::Adaptation });
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Marker {
    /// Time, s.
    pub time_s: f64,
    /// Kind (sets the colour).
    pub kind: MarkerKind,
}

impl Marker {
    /// A detection marker at `time_s`.
    pub fn detection(time_s: f64) -> Self {
        Self {
            time_s,
            kind: MarkerKind::Detection,
        }
    }

    /// An adaptation marker at `time_s`.
    pub fn adaptation(time_s: f64) -> Self {
        Self {
            time_s,
            kind: MarkerKind::Adaptation,
        }
    }
}

impl Marker {
    /// A classical-monitor alarm marker at `time_s`.
    pub fn classical(time_s: f64) -> Self {
        Self {
            time_s,
            kind: MarkerKind::Classical,
        }
    }

    /// A labelled-event marker at `time_s`.
    pub fn event(time_s: f64) -> Self {
        Self {
            time_s,
            kind: MarkerKind::Event,
        }
    }
}

impl From<&DetectionRecord> for Marker {
    fn from(d: &DetectionRecord) -> Self {
        Self::detection(d.time_s)
    }
}

impl From<&AdaptationRecord> for Marker {
    fn from(a: &AdaptationRecord) -> Self {
        Self::adaptation(a.time_s)
    }
}
