//! Aligning column expressions onto one time base by holding the latest value.

use std::collections::BTreeMap;

use super::expr::Expr;
use super::source::LogData;
use super::LogError;

/// A file, or a time segment of it: `FILE` or `FILE@FROM:TO` (seconds of the log's time;
/// either end may be left out).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Segment {
    /// The file.
    pub file: String,
    /// Start, s (inclusive); `None`: the log's start.
    pub from_s: Option<f64>,
    /// End, s (exclusive); `None`: the log's end.
    pub to_s: Option<f64>,
}

impl Segment {
    /// Parses `FILE`, `FILE@FROM:TO`, `FILE@FROM:` or `FILE@:TO`.
    ///
    /// ```
    /// use infotwin::logs::Segment;
    /// let s = Segment::parse("log171_10hz.csv@90:217")?;
    /// assert_eq!((s.from_s, s.to_s), (Some(90.0), Some(217.0)));
    /// assert_eq!(Segment::parse("a.csv")?.to_s, None);
    /// assert!(Segment::parse("a.csv@5:1").is_err());
    /// # Ok::<(), infotwin::logs::LogError>(())
    /// ```
    ///
    /// # Errors
    /// [`LogError::Argument`] for a bound that is not a finite number, or `FROM ≥ TO`.
    pub fn parse(text: &str) -> Result<Segment, LogError> {
        let bad = |m: &str| Err(LogError::argument("segment", text, m));
        let Some((file, span)) = text.rsplit_once('@') else {
            return Ok(Segment {
                file: text.to_string(),
                from_s: None,
                to_s: None,
            });
        };
        let Some((a, b)) = span.split_once(':') else {
            return bad("expected FILE@FROM:TO (seconds)");
        };
        let num = |s: &str| -> Result<Option<f64>, LogError> {
            let s = s.trim();
            if s.is_empty() {
                return Ok(None);
            }
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                _ => Err(LogError::argument(
                    "segment",
                    text,
                    format!("'{s}' is not a finite number of seconds"),
                )),
            }
        };
        let (from_s, to_s) = (num(a)?, num(b)?);
        if let (Some(f), Some(t)) = (from_s, to_s) {
            if f >= t {
                return bad("FROM must be before TO");
            }
        }
        if file.is_empty() {
            return bad("no file before '@'");
        }
        Ok(Segment {
            file: file.to_string(),
            from_s,
            to_s,
        })
    }

    /// True when `t` is inside.
    pub fn contains(&self, t: f64) -> bool {
        self.from_s.is_none_or(|f| t >= f) && self.to_s.is_none_or(|e| t < e)
    }

    /// As written.
    pub fn text(&self) -> String {
        let b = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
        match (self.from_s, self.to_s) {
            (None, None) => self.file.clone(),
            _ => format!("{}@{}:{}", self.file, b(self.from_s), b(self.to_s)),
        }
    }
}

/// What the alignment did to one expression.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ExprQuality {
    /// The expression.
    pub expr: String,
    /// Base times at which a column of it had no sample of its own, so that its latest
    /// earlier value was held.
    pub held: usize,
    /// Base times before any column of it had a sample: the value is missing (NaN, which the
    /// twin and the CUSUM skip).
    pub missing: usize,
    /// Empty cells of its columns inside the segment (skipped).
    pub empty_cells: usize,
    /// NaN or infinite cells of its columns inside the segment (skipped).
    pub non_finite_cells: usize,
}

/// Expressions aligned onto one time base: per base time, each expression's value.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Aligned {
    /// The segment.
    pub segment: Segment,
    /// What the base is (the CSV time column, or the topic whose timestamps it is).
    pub base: String,
    /// The base times inside the segment, s.
    pub time_s: Vec<f64>,
    /// Per expression, per base time: its value (NaN when missing).
    pub values: Vec<Vec<f64>>,
    /// Per expression: held, missing and skipped cells.
    pub quality: Vec<ExprQuality>,
    /// Rows the file had.
    pub rows: usize,
    /// Rows the file rejected, by reason.
    pub rejected_rows: BTreeMap<String, usize>,
}

/// The base times of `data`: for a CSV log every accepted row; for a binary log the
/// timestamps of the column `base_column`, or of the first column of topic `base_column`, or
/// (`None`) of the first column of the first expression.
///
/// # Errors
/// [`LogError::File`] when the base names no column or topic of the log.
pub fn base_times(
    data: &LogData,
    base_column: Option<&str>,
    exprs: &[Expr],
) -> Result<(String, Vec<f64>), LogError> {
    if let Some(clock) = &data.clock {
        return Ok((data.clock_name.clone(), clock.clone()));
    }
    let name = match base_column {
        Some(b) => b.to_string(),
        None => exprs
            .iter()
            .flat_map(|e| e.columns())
            .next()
            .map(str::to_string)
            .ok_or_else(|| LogError::file(&data.file, "no column to take the time base from"))?,
    };
    if let Some(s) = data.columns.get(&name) {
        return Ok((name, merged_times(s)));
    }
    let prefix = format!("{name}.");
    let mut of_topic: Vec<&String> = data
        .columns
        .keys()
        .filter(|k| k.starts_with(&prefix))
        .collect();
    of_topic.sort();
    match of_topic.first() {
        Some(k) => Ok((name.clone(), merged_times(&data.columns[*k]))),
        None => Err(LogError::file(
            &data.file,
            format!("the time base '{name}' is neither a column nor a topic of the log"),
        )),
    }
}

/// Every time a column had a record (a sample, or a skipped cell).
fn merged_times(s: &super::source::Series) -> Vec<f64> {
    let mut t: Vec<f64> = s
        .times
        .iter()
        .chain(&s.empty_at)
        .chain(&s.non_finite_at)
        .copied()
        .collect();
    t.sort_by(f64::total_cmp);
    t
}

/// Aligns `exprs` onto `base` (the times of `segment` only): at each base time every column
/// takes its latest sample at or before that time — never a later one — and each expression
/// is evaluated on those values. A column without any sample yet makes its expressions NaN
/// (missing). Samples taken before the segment's start may be held into it.
///
/// # Errors
/// [`LogError::File`] for a column the data do not hold, or a segment with no base time.
pub fn align(
    data: &LogData,
    exprs: &[Expr],
    base_name: &str,
    base: &[f64],
    segment: &Segment,
) -> Result<Aligned, LogError> {
    let times: Vec<f64> = base
        .iter()
        .copied()
        .filter(|&t| segment.contains(t))
        .collect();
    if times.is_empty() {
        return Err(LogError::file(
            &data.file,
            format!(
                "segment {} holds no time of the base '{base_name}' (the log spans {})",
                segment.text(),
                match (base.first(), base.last()) {
                    (Some(a), Some(b)) => format!("{a} s to {b} s"),
                    _ => "nothing".into(),
                }
            ),
        ));
    }
    let mut values = Vec::with_capacity(exprs.len());
    let mut quality = Vec::with_capacity(exprs.len());
    for e in exprs {
        let cols = e.columns();
        let mut series = Vec::with_capacity(cols.len());
        for c in &cols {
            series.push(data.columns.get(*c).ok_or_else(|| {
                LogError::file(&data.file, format!("no column '{c}' in the log"))
            })?);
        }
        let mut q = ExprQuality {
            expr: e.text.clone(),
            ..ExprQuality::default()
        };
        for s in &series {
            q.empty_cells += s.empty_at.iter().filter(|&&t| segment.contains(t)).count();
            q.non_finite_cells += s
                .non_finite_at
                .iter()
                .filter(|&&t| segment.contains(t))
                .count();
        }
        let mut next = vec![0usize; series.len()];
        let mut out = Vec::with_capacity(times.len());
        let mut current: Vec<f64> = vec![f64::NAN; series.len()];
        for &t in &times {
            let (mut held, mut missing) = (false, false);
            for (j, s) in series.iter().enumerate() {
                while next[j] < s.times.len() && s.times[next[j]] <= t {
                    next[j] += 1;
                }
                match next[j] {
                    0 => missing = true,
                    n => {
                        current[j] = s.values[n - 1];
                        held |= s.times[n - 1] < t;
                    }
                }
            }
            if missing {
                q.missing += 1;
                out.push(f64::NAN);
                continue;
            }
            q.held += usize::from(held);
            let by_name = |c: &str| {
                cols.iter()
                    .position(|x| *x == c)
                    .map_or(f64::NAN, |j| current[j])
            };
            out.push(e.eval(&by_name));
        }
        values.push(out);
        quality.push(q);
    }
    Ok(Aligned {
        segment: segment.clone(),
        base: base_name.to_string(),
        time_s: times,
        values,
        quality,
        rows: data.rows,
        rejected_rows: data.rejected_rows.clone(),
    })
}

impl Aligned {
    /// The base times from `from_s` (inclusive) to `to_s` (exclusive), as a new alignment
    /// (the quality counts stay those of the whole segment).
    pub fn cut(&self, from_s: f64, to_s: f64) -> Aligned {
        let keep: Vec<usize> = (0..self.time_s.len())
            .filter(|&k| self.time_s[k] >= from_s && self.time_s[k] < to_s)
            .collect();
        Aligned {
            segment: Segment {
                from_s: Some(from_s),
                to_s: Some(to_s),
                ..self.segment.clone()
            },
            time_s: keep.iter().map(|&k| self.time_s[k]).collect(),
            values: self
                .values
                .iter()
                .map(|v| keep.iter().map(|&k| v[k]).collect())
                .collect(),
            ..self.clone()
        }
    }

    /// The median interval between base times, s (NaN with fewer than two).
    pub fn median_dt_s(&self) -> f64 {
        let mut d: Vec<f64> = self.time_s.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return f64::NAN;
        }
        d.sort_by(f64::total_cmp);
        crate::stats::quantile_sorted(&d, 0.5).unwrap_or(f64::NAN)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logs::source::Series;

    fn series(t: &[f64], v: &[f64]) -> Series {
        Series {
            times: t.to_vec(),
            values: v.to_vec(),
            ..Series::default()
        }
    }

    #[test]
    fn holds_the_latest_value_and_never_looks_ahead() {
        let mut data = LogData {
            file: "x.ulg".into(),
            ..LogData::default()
        };
        // a at 10 Hz, b at 4 Hz, starting later
        data.columns.insert(
            "fast.a".into(),
            series(
                &[0.0, 0.1, 0.2, 0.3, 0.4, 0.5],
                &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            ),
        );
        data.columns
            .insert("slow.b".into(), series(&[0.15, 0.4], &[10.0, 20.0]));
        let has = |c: &str| data.columns.contains_key(c);
        let e = Expr::resolve("slow.b-fast.a", &has).unwrap();
        let (name, base) = base_times(&data, Some("fast"), std::slice::from_ref(&e)).unwrap();
        assert_eq!(name, "fast");
        let seg = Segment::parse("x.ulg").unwrap();
        let a = align(&data, &[e], &name, &base, &seg).unwrap();
        // t = 0, 0.1: b has no sample yet; 0.2, 0.3: b = 10 held; 0.4: b = 20 fresh; 0.5 held
        assert!(a.values[0][0].is_nan() && a.values[0][1].is_nan());
        assert_eq!(&a.values[0][2..], &[8.0, 7.0, 16.0, 15.0]);
        assert_eq!((a.quality[0].missing, a.quality[0].held), (2, 3));
        // a segment keeps earlier samples to hold, but only its own base times
        let seg = Segment::parse("x.ulg@0.3:").unwrap();
        let a2 = align(&data, &a_expr(&data), "fast", &base, &seg).unwrap();
        assert_eq!(a2.time_s, [0.3, 0.4, 0.5]);
        assert_eq!(a2.values[0], [7.0, 16.0, 15.0]);
        assert!(align(
            &data,
            &a_expr(&data),
            "fast",
            &base,
            &Segment::parse("x.ulg@9:10").unwrap()
        )
        .is_err());
    }

    fn a_expr(data: &LogData) -> Vec<Expr> {
        let has = |c: &str| data.columns.contains_key(c);
        vec![Expr::resolve("slow.b-fast.a", &has).unwrap()]
    }

    #[test]
    fn the_base_defaults_to_the_first_expression_column() {
        let mut data = LogData::default();
        data.columns
            .insert("t.x".into(), series(&[1.0, 2.0], &[0.0, 0.0]));
        let has = |c: &str| data.columns.contains_key(c);
        let e = Expr::resolve("t.x", &has).unwrap();
        assert_eq!(
            base_times(&data, None, std::slice::from_ref(&e)).unwrap().1,
            [1.0, 2.0]
        );
        assert!(base_times(&data, Some("nope"), &[e]).is_err());
    }
}
