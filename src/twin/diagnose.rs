use super::deviation::{Deviation, Direction, Metric};
use crate::signal::Cause;

/// Turns the deviations of an alarm into a cause. Object safe: the twin holds
/// `Box<dyn Diagnose + Send>`, so a user can replace the rules.
pub trait Diagnose {
    /// The cause of an alarm whose firing deviations are `evidence` (never empty).
    fn diagnose(&self, evidence: &[Deviation]) -> Cause;
}

/// The paper's reading (section V.B), as a rule list applied in order:
///
/// 1. `H(S)` **up** and the cross-entropy **up** while Λψ is not deviating → **sensor
///    degradation** (noise spreads the state over more bins and makes transitions look
///    unfamiliar, while the actions keep their effect);
/// 2. Λψ **up** → **constraints too tight**;
/// 3. Λψ **down** → **prediction model error**;
/// 4. ψ **down** (Λψ steady, since rules 2–3 did not match) → **model mismatch**;
/// 5. μψ **down** → **environment or dynamics changing**;
/// 6. baseline cross-entropy or local entanglement deviating alone → **model mismatch** (the
///    transition law moved away from the baseline's, which mutual information alone may miss);
/// 7. anything else → **unknown**.
///
/// The paper states rules 2–5; rule 1 answers its call to tell sensor degradation from
/// environmental change, and rule 6 covers the baseline-referenced measures. All are hypotheses
/// that the validation study tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PaperRules;

fn any(evidence: &[Deviation], metric: Metric, direction: Direction) -> bool {
    evidence
        .iter()
        .any(|d| d.metric == metric && d.direction == direction)
}

fn touches(evidence: &[Deviation], metric: Metric) -> bool {
    evidence.iter().any(|d| d.metric == metric)
}

impl Diagnose for PaperRules {
    fn diagnose(&self, e: &[Deviation]) -> Cause {
        use Direction::{Down, Up};
        let cross_up = any(e, Metric::CrossEntropy, Up) || any(e, Metric::CrossEntropyMean, Up);
        if any(e, Metric::EntropyS, Up) && cross_up && !touches(e, Metric::Asymmetry) {
            Cause::SensorDegradation
        } else if any(e, Metric::Asymmetry, Up) {
            Cause::ConstraintsTooTight
        } else if any(e, Metric::Asymmetry, Down) {
            Cause::PredictionModelError
        } else if any(e, Metric::Psi, Down) {
            Cause::ModelMismatch
        } else if any(e, Metric::Memory, Down) {
            Cause::EnvironmentChange
        } else if touches(e, Metric::CrossEntropy)
            || touches(e, Metric::CrossEntropyMean)
            || touches(e, Metric::LocalEntanglement)
            || touches(e, Metric::LocalEntanglementMean)
        {
            Cause::ModelMismatch
        } else {
            Cause::Unknown
        }
    }
}
