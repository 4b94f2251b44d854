//! PX4 ULog files (feature `ulog`), decoded by the `px4-ulog` crate.

use std::path::Path;

use px4_ulog::full_parser::{read_file, SomeVec};

use super::source::{BinaryBuilder, LogData};
use super::LogError;

/// The values of a decoded field as `f64` (`None` for text).
fn as_f64(v: &SomeVec) -> Option<Vec<f64>> {
    Some(match v {
        SomeVec::Int8(x) => x.iter().map(|&v| f64::from(v)).collect(),
        SomeVec::UInt8(x) => x.iter().map(|&v| f64::from(v)).collect(),
        SomeVec::Int16(x) => x.iter().map(|&v| f64::from(v)).collect(),
        SomeVec::UInt16(x) => x.iter().map(|&v| f64::from(v)).collect(),
        SomeVec::Int32(x) => x.iter().map(|&v| f64::from(v)).collect(),
        SomeVec::UInt32(x) => x.iter().map(|&v| f64::from(v)).collect(),
        SomeVec::Int64(x) => x.iter().map(|&v| v as f64).collect(),
        SomeVec::UInt64(x) => x.iter().map(|&v| v as f64).collect(),
        SomeVec::Float(x) => x.iter().map(|&v| f64::from(v)).collect(),
        SomeVec::Double(x) => x.clone(),
        SomeVec::Bool(x) => x.iter().map(|&v| f64::from(u8::from(v))).collect(),
        SomeVec::Char(_) => return None,
    })
}

/// Reads every numeric field of every logged topic: column `topic.field` (array elements
/// `topic.field[i]`; a second instance of a topic is `topic_1.field`), each sampled at its
/// topic's `timestamp`, in seconds from the log's first timestamp. A log cut short is read
/// up to the last complete message (counted in `rejected_rows` as `log_incomplete`).
///
/// # Errors
/// [`LogError::File`] when the file does not decode; [`LogError::At`] for a topic whose
/// timestamps go backwards (naming the topic's message number).
pub(crate) fn read(path: &Path) -> Result<LogData, LogError> {
    let file = path.display().to_string();
    let name = path
        .to_str()
        .ok_or_else(|| LogError::file(&file, "not a UTF-8 path"))?;
    // the decoder is another crate: a panic on a malformed file becomes an error here
    let parsed = std::panic::catch_unwind(|| read_file(name))
        .map_err(|_| LogError::file(&file, "not a readable PX4 ULog file (the decoder failed)"))?
        .map_err(|e| LogError::file(&file, format!("not a readable PX4 ULog file: {e}")))?;
    // topics and instances in a fixed order
    let mut topics: Vec<(String, &std::collections::HashMap<String, SomeVec>)> = Vec::new();
    for (topic, instances) in &parsed.messages {
        for (multi, fields) in instances {
            let t = match multi.value() {
                0 => topic.clone(),
                m => format!("{topic}_{m}"),
            };
            topics.push((t, fields));
        }
    }
    topics.sort_by(|a, b| a.0.cmp(&b.0));
    let stamps =
        |f: &std::collections::HashMap<String, SomeVec>| f.get("timestamp").and_then(as_f64);
    let start = topics
        .iter()
        .filter_map(|(_, f)| stamps(f))
        .flat_map(|t| t.first().copied())
        .fold(f64::INFINITY, f64::min);
    let mut b = BinaryBuilder::new(&file, "ulog");
    let mut records = 0usize;
    for (topic, fields) in &topics {
        let Some(ts) = stamps(fields) else { continue };
        records += ts.len();
        let mut names: Vec<&String> = fields.keys().filter(|k| *k != "timestamp").collect();
        names.sort();
        for field in names {
            let Some(values) = as_f64(&fields[field]) else {
                continue;
            };
            let column = format!("{topic}.{field}");
            for (i, (t, v)) in ts.iter().zip(values).enumerate() {
                b.push(&column, (t - start) / 1e6, v, i as u64 + 1)?;
            }
        }
    }
    let mut data = b.finish(records);
    if parsed.completeness.is_incomplete() {
        data.rejected_rows.insert("log_incomplete".into(), 1);
    }
    if data.columns.is_empty() {
        return Err(LogError::file(&file, "the ULog file logs no numeric field"));
    }
    Ok(data)
}
