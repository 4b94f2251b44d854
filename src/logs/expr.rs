//! Column expressions: a column, or the difference of two (`ATT_DesRoll-ATT_Roll`), either
//! side possibly a number (`120.4-XMEAS_9`), so that a tracking error needs no preprocessing.

use super::LogError;

/// One side of an [`Expr`].
#[derive(Clone, Debug, PartialEq)]
pub enum Operand {
    /// A column of the log.
    Column(String),
    /// A constant (a fixed setpoint).
    Constant(f64),
}

/// A column expression, resolved against a log's column names: `A` or `A-B`.
#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    /// The expression as written.
    pub text: String,
    /// The first term.
    pub left: Operand,
    /// The term subtracted, if any.
    pub minus: Option<Operand>,
}

fn operand(text: &str, has: &dyn Fn(&str) -> bool) -> Option<Operand> {
    if has(text) {
        return Some(Operand::Column(text.to_string()));
    }
    text.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .map(Operand::Constant)
}

impl Expr {
    /// Resolves `text` against the column names `has` knows: a whole column name first;
    /// else the one split at a `-` into two sides that are each a column or a number (not
    /// both numbers).
    ///
    /// ```
    /// use infotwin::logs::{Expr, Operand};
    /// let cols = ["RATE_RDes", "RATE_R", "XMEAS-9"];
    /// let has = |c: &str| cols.contains(&c);
    /// let e = Expr::resolve("RATE_RDes-RATE_R", &has)?;
    /// assert_eq!(e.minus, Some(Operand::Column("RATE_R".into())));
    /// assert_eq!(Expr::resolve("XMEAS-9", &has)?.minus, None); // a column with a dash
    /// assert!(Expr::resolve("120.4-XMEAS-9", &has).is_ok());
    /// assert!(Expr::resolve("RATE_Q", &has).is_err());
    /// # Ok::<(), infotwin::logs::LogError>(())
    /// ```
    ///
    /// # Errors
    /// [`LogError::Argument`] when no column or split matches (naming the closest columns),
    /// or when several splits do.
    pub fn resolve(text: &str, has: &dyn Fn(&str) -> bool) -> Result<Expr, LogError> {
        let text = text.trim();
        let bad = |m: String| Err(LogError::argument("column expression", text, m));
        if text.is_empty() {
            return bad("empty".into());
        }
        if has(text) {
            return Ok(Expr {
                text: text.to_string(),
                left: Operand::Column(text.to_string()),
                minus: None,
            });
        }
        let mut found = Vec::new();
        for (i, _) in text.match_indices('-').filter(|(i, _)| *i > 0) {
            let (l, r) = (text[..i].trim(), text[i + 1..].trim());
            if l.is_empty() || r.is_empty() {
                continue;
            }
            if let (Some(a), Some(b)) = (operand(l, has), operand(r, has)) {
                if matches!((&a, &b), (Operand::Constant(_), Operand::Constant(_))) {
                    continue;
                }
                found.push((a, b));
            }
        }
        match found.len() {
            1 => {
                let (left, minus) = found.remove(0);
                Ok(Expr {
                    text: text.to_string(),
                    left,
                    minus: Some(minus),
                })
            }
            0 => bad(if text.contains('-') {
                "no such column, and no split at a '-' into two columns (or a column and a \
                 number)"
                    .into()
            } else {
                "no such column".into()
            }),
            n => bad(format!(
                "ambiguous: {n} ways to split it at a '-' into two columns; rename a column"
            )),
        }
    }

    /// The columns it reads.
    pub fn columns(&self) -> Vec<&str> {
        [Some(&self.left), self.minus.as_ref()]
            .into_iter()
            .flatten()
            .filter_map(|o| match o {
                Operand::Column(c) => Some(c.as_str()),
                Operand::Constant(_) => None,
            })
            .collect()
    }

    /// Its value, given each column's value.
    pub fn eval(&self, value: &dyn Fn(&str) -> f64) -> f64 {
        let v = |o: &Operand| match o {
            Operand::Column(c) => value(c),
            Operand::Constant(x) => *x,
        };
        match &self.minus {
            None => v(&self.left),
            Some(m) => v(&self.left) - v(m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolves_columns_differences_and_constants() {
        let cols = ["a", "b", "a-b", "x"];
        let has = |c: &str| cols.contains(&c);
        // the whole name wins over a split
        assert_eq!(Expr::resolve("a-b", &has).unwrap().minus, None);
        let e = Expr::resolve("x - a", &has).unwrap();
        assert_eq!(e.columns(), ["x", "a"]);
        assert_eq!(e.eval(&|c| if c == "x" { 5.0 } else { 2.0 }), 3.0);
        let e = Expr::resolve("1e-3-x", &has).unwrap();
        assert_eq!(e.left, Operand::Constant(1e-3));
        assert_eq!(e.eval(&|_| 1.0), 1e-3 - 1.0);
        // "a-b-x" splits at either '-': only "a-b" − "x" names two columns ("b-x" is none)
        let e = Expr::resolve("a-b-x", &has).unwrap();
        assert_eq!(e.columns(), ["a-b", "x"]);
        let e = Expr::resolve("1-2", &has).unwrap_err().to_string();
        assert!(e.contains("'1-2'"), "{e}");
        let e = Expr::resolve("q", &has).unwrap_err().to_string();
        assert!(e.contains("no such column"), "{e}");
    }

    #[test]
    fn an_ambiguous_split_is_an_error() {
        let cols = ["p", "p-q", "q", "q-r", "r"];
        let has = |c: &str| cols.contains(&c);
        let e = Expr::resolve("p-q-r", &has).unwrap_err().to_string();
        assert!(e.contains("ambiguous"), "{e}");
    }
}
