//! `log.jsonl`: one JSON object per line, for every step (its loss terms)
//! and every validation. On resume the lines after the checkpoint's step
//! are dropped, so the log reads as one uninterrupted run.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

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
    Step(StepRecord),
}

impl Record {
    fn step(&self) -> u64 {
        match self {
            Record::Validation(v) => v.validation_step,
            Record::Step(s) => s.step,
        }
    }
}

pub struct Log {
    path: PathBuf,
    file: File,
    /// Everything logged so far (for the plot).
    pub records: Vec<Record>,
}

impl Log {
    /// Open `log.jsonl` in `out`, keeping only records up to `keep_until`
    /// (the step a resumed run starts after; 0 for a fresh run keeps the
    /// step-0 validation only if it is being resumed).
    pub fn open(out: &Path, keep_until: Option<u64>) -> Result<Log> {
        let path = out.join("log.jsonl");
        let mut records = Vec::new();
        if let (Some(limit), Ok(f)) = (keep_until, File::open(&path)) {
            for (i, line) in BufReader::new(f).lines().enumerate() {
                let line = line.with_context(|| format!("{}: cannot read", path.display()))?;
                let rec: Record = serde_json::from_str(&line).with_context(|| {
                    format!("{}: line {} is not a log record", path.display(), i + 1)
                })?;
                if rec.step() <= limit {
                    records.push(rec);
                }
            }
        }
        // Rewrite what is kept, then append.
        let mut file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(&path)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        for r in &records {
            writeln!(file, "{}", serde_json::to_string(r)?)?;
        }
        Ok(Log {
            path,
            file,
            records,
        })
    }

    pub fn push(&mut self, rec: Record) -> Result<()> {
        writeln!(self.file, "{}", serde_json::to_string(&rec)?)
            .and_then(|_| self.file.flush())
            .with_context(|| format!("{}: cannot write", self.path.display()))?;
        self.records.push(rec);
        Ok(())
    }
}
