use alloc::vec::Vec;

use super::alert::Alert;
use super::error::{at_least_one, positive, require, reserve_exact, SettingsError};

/// Settings of [`AlertRanker`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RankSettings {
    /// Radius of the safety tube around the reference, in the tracking error's units: the
    /// error the operator must not see exceeded. No default: it is the plant's.
    pub tube: f64,
    /// How far ahead impact and urgency look, in seconds. Default `5.0` s: the time an
    /// operator needs to act on an alert.
    pub horizon_s: f64,
    /// Number of recent tracking errors per channel the growth is fitted on (a ring, allocated
    /// once). Default `100` (2 s at 50 Hz).
    pub window: usize,
}

impl RankSettings {
    /// Settings for a tube of radius `tube`, the other settings at their defaults.
    pub fn with_tube(tube: f64) -> Self {
        RankSettings {
            tube,
            horizon_s: 5.0,
            window: 100,
        }
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`SettingsError::Invalid`] when `tube` or `horizon_s` is not finite and positive, or
    /// `window` is below 2 (a growth needs two points).
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive("tube", self.tube)?;
        positive("horizon_s", self.horizon_s)?;
        at_least_one("window", self.window as u64)?;
        require(self.window >= 2, "window", self.window as f64, "at least 2")
    }
}

/// What an [`AlertRanker`] predicts for one channel from its recent tracking errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outlook {
    /// The last tracking error's magnitude.
    pub error: f64,
    /// The least-squares growth of the error's magnitude over the window, per second.
    pub growth_per_s: f64,
    /// Impact: the predicted growth of the tracking error over the horizon, in tube radii,
    /// `max(0, growth)·horizon / tube`.
    pub impact: f64,
    /// Predicted time until the error leaves the tube, in seconds: `0` when it is already
    /// outside, `(tube − error)/growth` while it grows, `+∞` when it does not grow.
    pub time_to_tube_s: f64,
    /// Urgency, `horizon / (horizon + time_to_tube)`: `1` outside the tube, `½` when the
    /// error leaves it one horizon from now, `0` when it never does.
    pub urgency: f64,
    /// `impact × urgency`, the rank of the alert.
    pub score: f64,
}

/// An alert with the outlook of its channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RankedAlert {
    /// The alert.
    pub alert: Alert,
    /// Its channel's outlook (`None`: the ranker has too few finite errors for it).
    pub outlook: Option<Outlook>,
}

impl RankedAlert {
    /// The score, `-∞` without an outlook (ranked last).
    pub fn score(&self) -> f64 {
        self.outlook.map_or(f64::NEG_INFINITY, |o| o.score)
    }
}

/// Ranks [`Alert`]s by impact × urgency, as the paper asks of its alerts (section VI,
/// module 6): *impact* is the predicted growth of the tracking error, *urgency* how soon it
/// is predicted to leave the safety tube (see [`Outlook`]).
///
/// The caller feeds the tracking error of each channel every cycle
/// ([`observe`](Self::observe): the error of the axis or loop the channel watches);
/// [`rank`](Self::rank) orders alerts by their channel's score, highest first, ties by
/// severity (highest first), then by time (earliest first). The growth is the least-squares
/// slope of `|error|` against time over the last [`window`](RankSettings::window) finite
/// errors; non-finite errors and times are counted and skipped
/// ([`rejected`](Self::rejected)). Builds without the standard library; `observe` does not
/// allocate.
///
/// ```
/// use infotwin::adapt::{Alert, AlertRanker, RankSettings};
///
/// let mut ranker = AlertRanker::new(2, RankSettings::with_tube(1.0))?;
/// for k in 0..100 {
///     let t = k as f64 * 0.02;
///     ranker.observe(0, t, 0.1);           // steady, well inside the tube
///     ranker.observe(1, t, 0.2 + 0.2 * t); // growing by 0.2 per second
/// }
/// let alerts = [Alert::twin_stopped(2.0), Alert { channel: 1, ..Alert::twin_stopped(2.0) }];
/// let ranked = ranker.rank(&alerts);
/// assert_eq!(ranked[0].alert.channel, 1);
/// let o = ranked[0].outlook.unwrap();
/// assert!((o.growth_per_s - 0.2).abs() < 1e-9);
/// // leaves the tube in (1 − 0.596)/0.2 s
/// assert!((o.time_to_tube_s - (1.0 - 0.596) / 0.2).abs() < 1e-6);
/// assert_eq!(ranked[1].outlook.unwrap().score, 0.0);
/// # Ok::<(), infotwin::adapt::SettingsError>(())
/// ```
#[derive(Clone, Debug)]
pub struct AlertRanker {
    settings: RankSettings,
    /// Per channel: a ring of `(time, |error|)`, and the next slot to overwrite.
    rings: Vec<(Vec<(f64, f64)>, usize)>,
    rejected: u64,
}

impl AlertRanker {
    /// A ranker for `channels` channels.
    ///
    /// # Errors
    /// [`SettingsError`] from [`RankSettings::validate`], or when the rings cannot be
    /// allocated.
    pub fn new(channels: usize, settings: RankSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        let mut rings = Vec::new();
        reserve_exact(&mut rings, channels, "channels")?;
        for _ in 0..channels {
            let mut ring = Vec::new();
            reserve_exact(&mut ring, settings.window, "window")?;
            rings.push((ring, 0));
        }
        Ok(AlertRanker {
            settings,
            rings,
            rejected: 0,
        })
    }

    /// The settings in force.
    pub fn settings(&self) -> &RankSettings {
        &self.settings
    }

    /// Errors skipped: not finite, at a non-finite time, or for a channel out of range.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Records channel `channel`'s tracking error at `time_s`.
    pub fn observe(&mut self, channel: usize, time_s: f64, error: f64) {
        let window = self.settings.window;
        match self.rings.get_mut(channel) {
            Some((ring, head)) if error.is_finite() && time_s.is_finite() => {
                let e = (time_s, error.abs());
                if ring.len() < window {
                    ring.push(e);
                } else if let Some(slot) = ring.get_mut(*head) {
                    *slot = e;
                    *head = (*head + 1) % window;
                }
            }
            _ => self.rejected = self.rejected.saturating_add(1),
        }
    }

    /// Forgets every error recorded.
    pub fn reset(&mut self) {
        for (ring, head) in &mut self.rings {
            ring.clear();
            *head = 0;
        }
    }

    /// The outlook of `channel`, or `None` with fewer than two errors recorded, all at one
    /// time, or a channel out of range.
    pub fn outlook(&self, channel: usize) -> Option<Outlook> {
        let (ring, head) = self.rings.get(channel)?;
        let n = ring.len();
        if n < 2 {
            return None;
        }
        let nf = n as f64;
        let (mt, me) = ring
            .iter()
            .fold((0.0, 0.0), |(a, b), &(t, e)| (a + t / nf, b + e / nf));
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for &(t, e) in ring {
            sxy += (t - mt) * (e - me);
            sxx += (t - mt) * (t - mt);
        }
        if !(sxx.is_finite() && sxx > 0.0) {
            return None;
        }
        let growth = sxy / sxx;
        // the newest entry: the last pushed before the ring filled, else the one before head
        let last = if n < self.settings.window {
            ring[n - 1]
        } else {
            ring[(head + n - 1) % n]
        };
        let error = last.1;
        let RankSettings {
            tube, horizon_s, ..
        } = self.settings;
        let impact = growth.max(0.0) * horizon_s / tube;
        let time_to_tube_s = if error >= tube {
            0.0
        } else if growth > 0.0 {
            (tube - error) / growth
        } else {
            f64::INFINITY
        };
        let urgency = if time_to_tube_s.is_finite() {
            horizon_s / (horizon_s + time_to_tube_s)
        } else {
            0.0
        };
        let score = impact * urgency;
        score.is_finite().then_some(Outlook {
            error,
            growth_per_s: growth,
            impact,
            time_to_tube_s,
            urgency,
            score,
        })
    }

    /// `alerts` with their channels' outlooks, highest score first (ties: higher severity,
    /// then earlier time, then the given order). Alerts without an outlook come last.
    pub fn rank(&self, alerts: &[Alert]) -> Vec<RankedAlert> {
        let mut ranked: Vec<RankedAlert> = alerts
            .iter()
            .map(|&alert| RankedAlert {
                alert,
                outlook: self.outlook(alert.channel),
            })
            .collect();
        ranked.sort_by(|a, b| {
            b.score()
                .total_cmp(&a.score())
                .then(b.alert.severity.cmp(&a.alert.severity))
                .then(a.alert.time_s.total_cmp(&b.alert.time_s))
        });
        ranked
    }
}
