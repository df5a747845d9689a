//! `log.jsonl`: one JSON object per line, for every step (its loss terms),
//! every validation and, when asked, the process's resources. On resume the
//! lines after the checkpoint's step are dropped, so the log reads as one
//! uninterrupted run; a last line cut short by a killed run is dropped too.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::curves::Curves;
use super::resources::ResourceRecord;

/// One training step.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: u64,
    pub loss: f64,
    pub terms: BTreeMap<String, f64>,
    pub lr: f64,
    pub seconds: f64,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub skipped: bool,
}

/// One validation.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ValidationRecord {
    pub validation_step: u64,
    pub pairs: usize,
    pub d1_all: Option<f64>,
    pub d1_noc: Option<f64>,
    pub epe: Option<f64>,
    pub miou: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Record {
    Validation(ValidationRecord),
    Resources(ResourceRecord),
    Step(StepRecord),
}

impl Record {
    fn step(&self) -> u64 {
        match self {
            Record::Validation(v) => v.validation_step,
            Record::Resources(r) => r.resources_step,
            Record::Step(s) => s.step,
        }
    }
}

pub struct Log {
    path: PathBuf,
    file: File,
    /// What `curves.png` shows of everything logged so far.
    pub curves: Curves,
}

impl Log {
    /// Open `log.jsonl` in `out`, keeping only records up to `keep_until`
    /// (the step a resumed run starts after); `None` (a fresh run) starts
    /// an empty log.
    pub fn open(out: &Path, keep_until: Option<u64>) -> Result<Log> {
        let path = out.join("log.jsonl");
        let mut records = Vec::new();
        if let Some(limit) = keep_until {
            match std::fs::read_to_string(&path) {
                Ok(text) => records = parse(&path, &text, limit)?,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    return Err(e).with_context(|| format!("{}: cannot read", path.display()))
                }
            }
        }
        // What is kept replaces the file whole (a kill now loses nothing),
        // then new records are appended.
        let mut kept = String::new();
        for r in &records {
            kept.push_str(&serde_json::to_string(r)?);
            kept.push('\n');
        }
        layers::checkpoint::write_atomic(&path, kept.as_bytes())?;
        let file = OpenOptions::new()
            .append(true)
            .open(&path)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        let mut curves = Curves::default();
        records.iter().for_each(|r| curves.add(r));
        Ok(Log { path, file, curves })
    }

    pub fn push(&mut self, rec: Record) -> Result<()> {
        // One write of the whole line, so that a kill leaves at most one
        // partial line, the last.
        let mut line = serde_json::to_string(&rec)?;
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .with_context(|| format!("{}: cannot write", self.path.display()))?;
        self.curves.add(&rec);
        Ok(())
    }
}

/// The records of a log up to step `limit`. A last line without its
/// newline that does not parse was cut short by a kill and is dropped; any
/// other line that does not parse is an error.
fn parse(path: &Path, text: &str, limit: u64) -> Result<Vec<Record>> {
    let lines: Vec<&str> = text.split_terminator('\n').collect();
    let complete = text.ends_with('\n');
    let mut records = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let rec: Record = match serde_json::from_str(line) {
            Ok(r) => r,
            Err(_) if i + 1 == lines.len() && !complete => break,
            Err(e) => {
                return Err(e).with_context(|| {
                    format!("{}: line {} is not a log record", path.display(), i + 1)
                })
            }
        };
        if rec.step() <= limit {
            records.push(rec);
        }
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_cut_short_at_the_end_is_dropped_and_others_are_errors() {
        let step = |s: u64| {
            serde_json::to_string(&Record::Step(StepRecord {
                step: s,
                loss: 1.0,
                terms: BTreeMap::new(),
                lr: 1e-3,
                seconds: 0.1,
                skipped: false,
            }))
            .unwrap()
        };
        let p = Path::new("log.jsonl");
        let full = format!("{}\n{}\n{}\n", step(1), step(2), step(3));
        assert_eq!(parse(p, &full, 2).unwrap().len(), 2);
        let cut = &full[..full.len() - 5];
        assert_eq!(parse(p, cut, 10).unwrap().len(), 2);
        let bad_middle = format!("{}\n{{\"step\": \n{}\n", step(1), step(3));
        let e = parse(p, &bad_middle, 10).unwrap_err();
        assert!(format!("{e:#}").contains("line 2"), "{e:#}");
    }
}
