//! ArduPilot DataFlash files (feature `dataflash`), decoded by the `ardupilot-binlog` crate.

use std::path::Path;

use super::source::{BinaryBuilder, LogData};
use super::LogError;

/// Reads every numeric field of every message: column `MSG.Field` (as `mavlogdump.py` names
/// them), sampled at the message's time since boot in seconds (`TimeUS`, or `TimeMS` in older
/// logs). Messages without a time field (FMT, PARM of old logs, …) are counted in
/// `rejected_rows` as `no_timestamp`; records the decoder cannot read stop the reading
/// (counted as `undecodable_tail`).
///
/// # Errors
/// [`LogError::File`] when the file does not open; [`LogError::At`] for a message type whose
/// time goes backwards.
pub(crate) fn read(path: &Path) -> Result<LogData, LogError> {
    let file = path.display().to_string();
    let log = ardupilot_binlog::File::open(path)
        .map_err(|e| LogError::file(&file, format!("not a readable DataFlash log: {e}")))?;
    let entries = log
        .entries()
        .map_err(|e| LogError::file(&file, format!("not a readable DataFlash log: {e}")))?;
    // the decoder is another crate: a panic on a malformed file becomes an error here
    let decoded: Vec<_> = std::panic::catch_unwind(move || entries.collect())
        .map_err(|_| LogError::file(&file, "not a readable DataFlash log (the decoder failed)"))?;
    let mut b = BinaryBuilder::new(&file, "dataflash");
    let (mut records, mut no_time, mut tail) = (0usize, 0usize, 0usize);
    for entry in decoded {
        let Ok(e) = entry else {
            tail += 1;
            break;
        };
        records += 1;
        let t = match e.timestamp_usec {
            Some(us) => us as f64 / 1e6,
            None => match e.get_f64("TimeMS") {
                Some(ms) => ms / 1e3,
                None => {
                    no_time += 1;
                    continue;
                }
            },
        };
        for (label, value) in e.fields() {
            if label == "TimeUS" || label == "TimeMS" {
                continue;
            }
            if let Some(v) = value.as_f64() {
                b.push(&format!("{}.{label}", e.name), t, v, records as u64)?;
            }
        }
    }
    let mut data = b.finish(records);
    if no_time > 0 {
        data.rejected_rows.insert("no_timestamp".into(), no_time);
    }
    if tail > 0 {
        data.rejected_rows.insert("undecodable_tail".into(), tail);
    }
    if data.columns.is_empty() {
        return Err(LogError::file(
            &file,
            "the DataFlash log has no timestamped numeric field",
        ));
    }
    Ok(data)
}
