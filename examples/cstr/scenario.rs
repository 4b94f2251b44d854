//! Scenarios (faults on the true reactor) and the reference: set-point changes of the reactor
//! temperature around the unstable operating point.
//!
//! No published magnitudes exist for these faults; they are our choice, sized so that the
//! fixed MPC visibly degrades without losing the reactor:
//!
//! | scenario | kind | fault from 40 min |
//! |---|---|---|
//! | `nominal` | — | none |
//! | `catalyst-decay` | gradual | k₀ decays exponentially, −30 % after 80 min |
//! | `fouling` | gradual | UA falls linearly by 40 % over 20 min, then stays |
//! | `feed-temp` | abrupt | T_f steps +5 K |
//! | `feed-conc` | abrupt | C_Af steps −0.1 mol/L (−10 %) |

use crate::plant::Cstr;

/// Fault onset, min.
pub const FAULT_TIME_MIN: f64 = 40.0;

/// A scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scenario {
    /// No fault.
    Nominal,
    /// Catalyst deactivation.
    CatalystDecay,
    /// Jacket fouling.
    Fouling,
    /// Feed temperature step.
    FeedTemp,
    /// Feed concentration step.
    FeedConc,
}

const ALL: [Scenario; 5] = [
    Scenario::Nominal,
    Scenario::CatalystDecay,
    Scenario::Fouling,
    Scenario::FeedTemp,
    Scenario::FeedConc,
];

impl Scenario {
    /// Every scenario.
    pub fn all() -> &'static [Scenario] {
        &ALL
    }

    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Nominal => "nominal",
            Scenario::CatalystDecay => "catalyst-decay",
            Scenario::Fouling => "fouling",
            Scenario::FeedTemp => "feed-temp",
            Scenario::FeedConc => "feed-conc",
        }
    }

    /// The scenario called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        ALL.iter().copied().find(|s| s.name() == name)
    }

    /// One line.
    pub fn description(self) -> &'static str {
        match self {
            Scenario::Nominal => "no fault",
            Scenario::CatalystDecay => {
                "catalyst activity decays exponentially from 40 min (-30 % after 80 min)"
            }
            Scenario::Fouling => "jacket fouling: UA falls by 40 % over 20 min from 40 min",
            Scenario::FeedTemp => "feed temperature steps +5 K at 40 min",
            Scenario::FeedConc => "feed concentration steps -0.1 mol/L at 40 min",
        }
    }

    /// `"abrupt"` or `"gradual"` (`None` for nominal).
    pub fn kind(self) -> Option<&'static str> {
        match self {
            Scenario::Nominal => None,
            Scenario::CatalystDecay | Scenario::Fouling => Some("gradual"),
            Scenario::FeedTemp | Scenario::FeedConc => Some("abrupt"),
        }
    }

    /// Fault onset, s.
    pub fn fault_time_s(self) -> Option<f64> {
        (self != Scenario::Nominal).then_some(FAULT_TIME_MIN * 60.0)
    }

    /// Sets the reactor's faults for time `t_s`.
    pub fn apply(self, t_s: f64, cstr: &mut Cstr) {
        self.apply_scaled(t_s, 1.0, cstr);
    }

    /// [`apply`](Self::apply) with the fault's magnitude scaled by `severity` (1 = as
    /// described; ½ and ¼ for the validation study): the activity lost, the UA lost, the
    /// feed-temperature and feed-concentration steps.
    pub fn apply_scaled(self, t_s: f64, severity: f64, cstr: &mut Cstr) {
        let sv = severity;
        let since = t_s / 60.0 - FAULT_TIME_MIN;
        if since < 0.0 {
            return;
        }
        match self {
            Scenario::Nominal => {}
            Scenario::CatalystDecay => {
                cstr.faults.activity = ((1.0 - 0.3 * sv).ln() * since / 80.0).exp();
            }
            Scenario::Fouling => cstr.faults.ua_scale = 1.0 - 0.4 * sv * (since / 20.0).min(1.0),
            Scenario::FeedTemp => cstr.faults.tf_offset = 5.0 * sv,
            Scenario::FeedConc => cstr.faults.caf_offset = -0.1 * sv,
        }
    }
}

/// Reactor temperature set points `(from minute, K)`, reached by ramps of [`RAMP_K_PER_MIN`].
pub const SET_POINTS: [(f64, f64); 4] = [(0.0, 350.0), (20.0, 355.0), (60.0, 345.0), (90.0, 350.0)];
/// Set-point ramp rate, K/min.
pub const RAMP_K_PER_MIN: f64 = 1.0;

/// The temperature set point at `t_s`, K.
pub fn set_point(t_s: f64) -> f64 {
    let t = t_s / 60.0;
    let mut sp = SET_POINTS[0].1;
    for &(from, target) in &SET_POINTS[1..] {
        if t <= from {
            break;
        }
        let ramp = (t - from) * RAMP_K_PER_MIN;
        sp = if target > sp {
            (sp + ramp).min(target)
        } else {
            (sp - ramp).max(target)
        };
    }
    sp
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{CstrParams, Faults};

    #[test]
    fn names_round_trip_and_faults_start_at_40_min() {
        for &s in Scenario::all() {
            assert_eq!(Scenario::from_name(s.name()), Some(s));
            let mut c = Cstr::new(CstrParams::default(), 0.5, 350.0, 300.0, 1);
            s.apply(39.9 * 60.0, &mut c);
            assert_eq!(c.faults, crate::plant::Faults::default());
            s.apply(120.0 * 60.0, &mut c);
            assert_eq!(
                c.faults == crate::plant::Faults::default(),
                s == Scenario::Nominal
            );
        }
        let mut c = Cstr::new(CstrParams::default(), 0.5, 350.0, 300.0, 1);
        Scenario::CatalystDecay.apply(120.0 * 60.0, &mut c);
        assert!((c.faults.activity - 0.7).abs() < 1e-12);

        // the onset itself: nothing 1 ms before 40 min; at 40 min the abrupt faults are at full
        // size and the gradual ones start from zero (continuous), departing 1 ms later
        let faults_at = |s: Scenario, t_s: f64| {
            let mut c = Cstr::new(CstrParams::default(), 0.5, 350.0, 300.0, 1);
            s.apply(t_s, &mut c);
            c.faults
        };
        let none = Faults::default();
        let onset = 40.0 * 60.0;
        for &s in Scenario::all() {
            let expected_onset = (s != Scenario::Nominal).then_some(onset);
            assert_eq!(s.fault_time_s(), expected_onset, "{s:?}");
            assert_eq!(faults_at(s, onset - 1e-3), none, "{s:?} before 40 min");
            let (at, after) = (faults_at(s, onset), faults_at(s, onset + 1e-3));
            match s {
                Scenario::Nominal => assert!(at == none && after == none),
                // abrupt: the offset from the onset on
                Scenario::FeedTemp | Scenario::FeedConc => {
                    let step = match s {
                        Scenario::FeedTemp => Faults {
                            tf_offset: 5.0,
                            ..none
                        },
                        _ => Faults {
                            caf_offset: -0.1,
                            ..none
                        },
                    };
                    assert_eq!(at, step);
                    assert_eq!(after, at);
                }
                // gradual: nothing at the onset, then only the decaying factor, below 1
                Scenario::CatalystDecay | Scenario::Fouling => {
                    let (factor, only) = match s {
                        Scenario::CatalystDecay => (
                            after.activity,
                            Faults {
                                activity: after.activity,
                                ..none
                            },
                        ),
                        _ => (
                            after.ua_scale,
                            Faults {
                                ua_scale: after.ua_scale,
                                ..none
                            },
                        ),
                    };
                    assert_eq!(at, none);
                    assert!(factor < 1.0, "{after:?}");
                    assert_eq!(after, only);
                }
            }
        }
    }

    #[test]
    fn set_points_ramp_between_operating_points() {
        assert_eq!(set_point(0.0), 350.0);
        assert_eq!(set_point(22.0 * 60.0), 352.0);
        assert_eq!(set_point(30.0 * 60.0), 355.0);
        assert_eq!(set_point(65.0 * 60.0), 350.0);
        assert_eq!(set_point(80.0 * 60.0), 345.0);
        assert_eq!(set_point(119.0 * 60.0), 350.0);
    }
}
