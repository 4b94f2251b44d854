//! Channels over column expressions, and aligned logs as [`Recording`]s.

use crate::fit::{Labels, Recording};
use crate::metrics::EntropyEstimator;
use crate::twin::ChannelSpec;

use super::align::Aligned;
use super::expr::Expr;
use super::LogError;

/// One twin channel over a log: its name, the expressions forming `S` and `A`, and the lag
/// `S' = S(t + lag)`. Written `NAME:s=EXPR[,EXPR]:a=EXPR[,EXPR][:lag=K]`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogChannel {
    /// Channel name.
    pub name: String,
    /// Expressions forming `S`.
    pub s: Vec<String>,
    /// Expressions forming `A`.
    pub a: Vec<String>,
    /// Lag, cycles.
    pub lag: usize,
}

impl LogChannel {
    /// Parses `NAME:s=EXPR[,EXPR]:a=EXPR[,EXPR][:lag=K]`; without `lag=`, `default_lag`.
    ///
    /// ```
    /// use infotwin::logs::LogChannel;
    /// let c = LogChannel::parse("roll:s=RATE_RDes-RATE_R:a=RATE_ROut:lag=2", 1)?;
    /// assert_eq!((c.s[0].as_str(), c.a[0].as_str(), c.lag), ("RATE_RDes-RATE_R", "RATE_ROut", 2));
    /// assert!(LogChannel::parse("roll:s=x", 1).is_err()); // no A
    /// # Ok::<(), infotwin::logs::LogError>(())
    /// ```
    ///
    /// # Errors
    /// [`LogError::Argument`] naming what is missing or malformed.
    pub fn parse(text: &str, default_lag: usize) -> Result<LogChannel, LogError> {
        let bad = |m: &str| Err(LogError::argument("channel", text, m));
        let mut parts = text.split(':');
        let name = parts.next().unwrap_or_default().trim();
        if name.is_empty() || name.contains('=') {
            return bad("expected NAME:s=EXPR[,EXPR]:a=EXPR[,EXPR][:lag=K]");
        }
        let (mut s, mut a, mut lag) = (Vec::new(), Vec::new(), None);
        for p in parts {
            let list = |v: &str| -> Vec<String> {
                v.split(',')
                    .map(|x| x.trim().to_string())
                    .filter(|x| !x.is_empty())
                    .collect()
            };
            match p.split_once('=') {
                Some(("s", v)) if s.is_empty() => s = list(v),
                Some(("a", v)) if a.is_empty() => a = list(v),
                Some(("lag", v)) if lag.is_none() => match v.trim().parse::<usize>() {
                    Ok(k) if k >= 1 => lag = Some(k),
                    _ => return bad("lag must be a whole number of cycles, at least 1"),
                },
                _ => {
                    return bad(&format!(
                        "unexpected part '{p}' (s=, a= and lag= once each)"
                    ))
                }
            }
        }
        if s.is_empty() {
            return bad("no S expressions (s=EXPR[,EXPR])");
        }
        if a.is_empty() {
            return bad("no A expressions (a=EXPR[,EXPR])");
        }
        Ok(LogChannel {
            name: name.to_string(),
            s,
            a,
            lag: lag.unwrap_or(default_lag),
        })
    }

    /// As written on the command line.
    pub fn text(&self) -> String {
        format!(
            "{}:s={}:a={}:lag={}",
            self.name,
            self.s.join(","),
            self.a.join(","),
            self.lag
        )
    }
}

/// The channels of a twin over a log, with the distinct expressions they read: a
/// recording's inputs are [`inputs`](Self::inputs) (each channel's `S` features index into
/// them) and its actions [`actions`](Self::actions).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogLayout {
    /// The channels.
    pub channels: Vec<LogChannel>,
    /// The distinct `S` expressions, in order of first use.
    pub inputs: Vec<String>,
    /// The distinct `A` expressions, in order of first use.
    pub actions: Vec<String>,
}

fn distinct<'a>(all: impl Iterator<Item = &'a String>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for e in all {
        if !out.contains(e) {
            out.push(e.clone());
        }
    }
    out
}

impl LogLayout {
    /// The layout of `channels`.
    ///
    /// # Errors
    /// [`LogError::Argument`] for no channel or two channels of one name.
    pub fn new(channels: Vec<LogChannel>) -> Result<LogLayout, LogError> {
        if channels.is_empty() {
            return Err(LogError::argument(
                "channel",
                "",
                "at least one --channel is needed",
            ));
        }
        for (i, c) in channels.iter().enumerate() {
            if channels[..i].iter().any(|o| o.name == c.name) {
                return Err(LogError::argument("channel", &c.text(), "name used twice"));
            }
        }
        Ok(LogLayout {
            inputs: distinct(channels.iter().flat_map(|c| c.s.iter())),
            actions: distinct(channels.iter().flat_map(|c| c.a.iter())),
            channels,
        })
    }

    /// Every expression: the inputs, then the actions.
    pub fn expressions(&self) -> Vec<String> {
        self.inputs.iter().chain(&self.actions).cloned().collect()
    }

    /// The twin's channel specs (window and estimator for all).
    pub fn specs(&self, window: usize, estimator: EntropyEstimator) -> Vec<ChannelSpec> {
        let index = |list: &[String], e: &String| list.iter().position(|x| x == e).unwrap_or(0);
        self.channels
            .iter()
            .map(|c| ChannelSpec {
                name: c.name.clone(),
                s_features: c.s.iter().map(|e| index(&self.inputs, e)).collect(),
                a_features: c.a.iter().map(|e| index(&self.actions, e)).collect(),
                lag: c.lag,
                window,
                estimator,
            })
            .collect()
    }

    /// Resolves every expression against `has` (a log's columns).
    ///
    /// # Errors
    /// [`LogError::Argument`] from [`Expr::resolve`], prefixed with the file.
    pub fn resolve(&self, file: &str, has: &dyn Fn(&str) -> bool) -> Result<Vec<Expr>, LogError> {
        self.expressions()
            .iter()
            .map(|e| Expr::resolve(e, has).map_err(|err| LogError::file(file, err.to_string())))
            .collect()
    }

    /// An aligned log (its values in [`expressions`](Self::expressions) order) as a recording
    /// at period `dt_s`: cycle `k` is base time `k`. The tracking error is not recorded (NaN).
    ///
    /// # Errors
    /// [`LogError::Fit`] for a bad period or labels.
    pub fn recording(
        &self,
        aligned: &Aligned,
        dt_s: f64,
        labels: Labels,
    ) -> Result<Recording, LogError> {
        let (ni, na) = (self.inputs.len(), self.actions.len());
        let rec_err = |e| {
            LogError::Fit(crate::fit::FitError::Recording {
                role: "log",
                index: 0,
                source: e,
            })
        };
        let mut rec = Recording::new(dt_s, ni, na, 0, labels).map_err(rec_err)?;
        let (mut x, mut u) = (vec![0.0; ni], vec![0.0; na]);
        for k in 0..aligned.time_s.len() {
            for (j, v) in x.iter_mut().enumerate() {
                *v = aligned.values[j][k];
            }
            for (j, v) in u.iter_mut().enumerate() {
                *v = aligned.values[ni + j][k];
            }
            rec.push(&x, &u, f64::NAN, &[]).map_err(rec_err)?;
        }
        Ok(rec)
    }
}
