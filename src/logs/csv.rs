//! A CSV file with a header row: the used columns of every data row, as text.

use super::error::{At, LogError};

/// The used columns of a CSV file: per data row its 1-based line in the file and the cells
/// (`None` for an empty cell), in the order the columns were asked for.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CsvTable {
    /// The file's name, as given (for messages).
    pub file: String,
    /// The columns read, in the order asked.
    pub names: Vec<String>,
    /// Per data row: its line in the file and the cells.
    pub rows: Vec<(u64, Vec<Option<String>>)>,
}

/// 1-based line numbers of byte offsets, counted from the `\n` bytes (the CSV reader's own
/// count is off by one after CRLF line ends). Offsets must be asked in increasing order.
struct Lines<'a> {
    bytes: &'a [u8],
    offset: usize,
    line: u64,
}

impl Lines<'_> {
    fn at(&mut self, byte: u64) -> u64 {
        let mut end = usize::try_from(byte)
            .unwrap_or(usize::MAX)
            .min(self.bytes.len());
        // after a CRLF the reader places the next record at the `\n`: it belongs before it
        if self.bytes.get(end) == Some(&b'\n') {
            end += 1;
        }
        if end > self.offset {
            self.line += self.bytes[self.offset..end]
                .iter()
                .filter(|&&b| b == b'\n')
                .count() as u64;
            self.offset = end;
        }
        self.line
    }
}

/// A CSV reading error naming the file, the row and the line.
fn csv_error(file: &str, e: &csv::Error, row: u64, lines: &mut Lines<'_>) -> LogError {
    let line = e.position().map_or(0, |p| lines.at(p.byte()));
    let at = At {
        row,
        line,
        column: String::new(),
    };
    let message = match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("{len} field(s), but the header has {expected_len} (ragged row)"),
        csv::ErrorKind::Io(io) => format!("cannot read the input: {io}"),
        _ => format!("malformed CSV: {e}"),
    };
    LogError::at(file, at, message)
}

impl CsvTable {
    /// The header of a CSV text (trimmed names).
    ///
    /// # Errors
    /// [`LogError::File`] for an empty input or an unreadable header.
    pub fn header(file: &str, bytes: &[u8]) -> Result<Vec<String>, LogError> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(bytes);
        let header: Vec<String> = reader
            .byte_headers()
            .map_err(|e| {
                LogError::file(
                    file,
                    format!("line 1 (header): cannot read the CSV header: {e}"),
                )
            })?
            .iter()
            .map(|h| String::from_utf8_lossy(h).into_owned())
            .collect();
        if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
            return Err(LogError::file(file, "empty input: no CSV header"));
        }
        Ok(header)
    }

    /// Reads the columns `wanted` of a CSV text with a header row (cells trimmed; a UTF-8
    /// byte-order mark is skipped). A non-UTF-8 byte is an error only in a used column.
    ///
    /// # Errors
    /// [`LogError`] naming the file and, where there is one, the row, line and column: an
    /// empty input, a column missing from the header or present twice, a ragged row, text
    /// that is not UTF-8, no data row.
    pub fn parse(file: &str, bytes: &[u8], wanted: &[String]) -> Result<CsvTable, LogError> {
        let header = Self::header(file, bytes)?;
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(bytes);
        // the header was read above; read it again to position the reader
        let _ = reader.byte_headers();
        let head = At {
            row: 0,
            line: 1,
            column: String::new(),
        };
        let mut idx = Vec::with_capacity(wanted.len());
        for w in wanted {
            let mut at = header.iter().enumerate().filter(|(_, h)| *h == w);
            match (at.next(), at.next()) {
                (Some((i, _)), None) => idx.push(i),
                (Some((i, _)), Some((j, _))) => {
                    return Err(LogError::at(
                        file,
                        head,
                        format!(
                            "column '{w}' appears more than once (columns {} and {}); which \
                             one to use is ambiguous",
                            i + 1,
                            j + 1
                        ),
                    ))
                }
                (None, _) => {
                    return Err(LogError::at(
                        file,
                        head,
                        format!("column '{w}' not found in header ({})", header.join(",")),
                    ))
                }
            }
        }
        let mut rows = Vec::new();
        let mut rec = csv::ByteRecord::new();
        let mut lines = Lines {
            bytes,
            offset: 0,
            line: 1,
        };
        loop {
            let row = rows.len() as u64 + 1;
            match reader.read_byte_record(&mut rec) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => return Err(csv_error(file, &e, row, &mut lines)),
            }
            let line = rec.position().map_or(0, |p| lines.at(p.byte()));
            let mut cells = Vec::with_capacity(idx.len());
            for (c, &i) in idx.iter().enumerate() {
                let cell = match rec.get(i).filter(|c| !c.is_empty()) {
                    None => None,
                    Some(b) => Some(
                        std::str::from_utf8(b)
                            .map_err(|_| {
                                let at = At {
                                    row,
                                    line,
                                    column: wanted[c].clone(),
                                };
                                LogError::at(file, at, "not valid UTF-8 text")
                            })?
                            .to_owned(),
                    ),
                };
                cells.push(cell);
            }
            rows.push((line, cells));
        }
        if rows.is_empty() {
            return Err(LogError::file(file, "empty input: no data rows"));
        }
        Ok(CsvTable {
            file: file.to_string(),
            names: wanted.to_vec(),
            rows,
        })
    }

    /// Where cell `(row, col)` is (`row` 0-based into [`rows`](Self::rows)).
    pub fn at(&self, row: usize, col: usize) -> At {
        At {
            row: row as u64 + 1,
            line: self.rows.get(row).map_or(0, |r| r.0),
            column: self.names.get(col).cloned().unwrap_or_default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn reads_used_columns_with_lines_and_empty_cells() {
        let t =
            CsvTable::parse("f.csv", b"a,b,c\r\n1,,3\r\n4,5,6\r\n", &names(&["c", "b"])).unwrap();
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0], (2, vec![Some("3".into()), None]));
        assert_eq!(t.rows[1], (3, vec![Some("6".into()), Some("5".into())]));
        assert_eq!(t.at(1, 0).to_string(), "row 2 (line 3), column 'c'");
    }

    #[test]
    fn header_errors_name_the_file_and_the_column() {
        let e = CsvTable::parse("f.csv", b"a,a\n1,2\n", &names(&["a"])).unwrap_err();
        assert!(e.to_string().starts_with("f.csv: line 1 (header)"), "{e}");
        assert!(
            e.to_string().contains("more than once (columns 1 and 2)"),
            "{e}"
        );
        let e = CsvTable::parse("f.csv", b"a,b\n1,2\n", &names(&["z"])).unwrap_err();
        assert!(e.to_string().contains("column 'z' not found"), "{e}");
        let e = CsvTable::parse("f.csv", b"a,b\n1,2\n3\n", &names(&["a"])).unwrap_err();
        assert!(e.to_string().contains("row 2 (line 3)"), "{e}");
        assert!(e.to_string().contains("ragged"), "{e}");
        let e = CsvTable::parse("f.csv", b"", &names(&["a"])).unwrap_err();
        assert!(e.to_string().contains("empty input"), "{e}");
    }
}
