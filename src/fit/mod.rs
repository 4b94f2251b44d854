//! Fitting a twin to a controller from recorded closed loops: bin edges, the fleet baseline,
//! thresholds calibrated to a false-alarm rate and verified on held-out recordings.

mod recording;

pub use recording::{hours, Labels, Recording, RecordingError};
