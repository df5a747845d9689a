//! `log.jsonl`: one JSON object per line, for every step (its loss terms),
//! every validation and, when asked, the process's resources. On resume the
//! lines after the checkpoint's step are dropped, so the log reads as one
//! uninterrupted run; a last line cut short by a killed run is dropped too.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::curves::Curves;
use super::resources::ResourceRecord;

/// One training step. A loss or term that is NaN or ±∞ (a step skipped
/// by `--skip-nonfinite`) is written as the string `"NaN"`, `"inf"` or
/// `"-inf"`, which JSON has no number for, and read back as that value.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: u64,
    #[serde(with = "any_float")]
    pub loss: f64,
    #[serde(with = "any_float::map")]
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

/// f64 in JSON including NaN and ±∞, as strings (serde_json would write
/// `null`, which a reader cannot tell from a missing value).
mod any_float {
    use serde::{de, Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Number(f64),
        Text(String),
    }

    fn to_repr(v: f64) -> Repr {
        match v {
            v if v.is_finite() => Repr::Number(v),
            v if v.is_nan() => Repr::Text("NaN".into()),
            v if v > 0.0 => Repr::Text("inf".into()),
            _ => Repr::Text("-inf".into()),
        }
    }

    fn from_repr<E: de::Error>(r: Repr) -> Result<f64, E> {
        match r {
            Repr::Number(v) => Ok(v),
            Repr::Text(t) => match t.as_str() {
                "NaN" => Ok(f64::NAN),
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                _ => Err(E::custom(format!(
                    "'{t}' is not a number (expected a number, \"NaN\", \"inf\" or \"-inf\")"
                ))),
            },
        }
    }

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        to_repr(*v).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        from_repr(Repr::deserialize(d)?)
    }

    /// The same for the values of a map.
    pub mod map {
        use std::collections::BTreeMap;

        use serde::{Deserialize, Deserializer, Serializer};

        pub fn serialize<S: Serializer>(
            m: &BTreeMap<String, f64>,
            s: S,
        ) -> Result<S::Ok, S::Error> {
            s.collect_map(m.iter().map(|(k, v)| (k, super::to_repr(*v))))
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(
            d: D,
        ) -> Result<BTreeMap<String, f64>, D::Error> {
            BTreeMap::<String, super::Repr>::deserialize(d)?
                .into_iter()
                .map(|(k, r)| super::from_repr(r).map(|v| (k, v)))
                .collect()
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
    /// an empty log. The records are read one line at a time into the
    /// curves, and the log, in step order, is cut after the last one kept:
    /// resuming a long run holds none of it in memory.
    pub fn open(out: &Path, keep_until: Option<u64>) -> Result<Log> {
        let path = out.join("log.jsonl");
        let mut curves = Curves::default();
        let existing = match keep_until {
            None => None,
            Some(limit) => match File::open(&path) {
                Ok(f) => Some(scan(&path, BufReader::new(f), limit, &mut curves)?),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                Err(e) => {
                    return Err(e).with_context(|| format!("{}: cannot read", path.display()))
                }
            },
        };
        let file = match existing {
            Some(kept) => {
                let mut file = OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .with_context(|| format!("{}: cannot write", path.display()))?;
                cut(&mut file, kept).with_context(|| {
                    format!("{}: cannot cut after step {keep_until:?}", path.display())
                })?;
                file
            }
            None => {
                layers::write_atomic(&path, b"")?;
                OpenOptions::new()
                    .append(true)
                    .open(&path)
                    .with_context(|| format!("{}: cannot write", path.display()))?
            }
        };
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

/// What of a log is kept: its first `bytes`, whose last line lacks its
/// newline where `add_newline`.
#[derive(Debug, PartialEq)]
struct Kept {
    bytes: u64,
    add_newline: bool,
}

/// Feed the records of a log up to step `limit` to `curves`, and say how
/// much of the log holds them (the log is in step order, so they are its
/// beginning). A last line without its newline was cut short by a kill:
/// dropped if it does not parse, kept and given its newline if it does.
/// Any other line that does not parse is an error.
fn scan(path: &Path, mut log: impl BufRead, limit: u64, curves: &mut Curves) -> Result<Kept> {
    let mut kept = Kept {
        bytes: 0,
        add_newline: false,
    };
    let mut line = Vec::new();
    for number in 1.. {
        line.clear();
        let n = log
            .read_until(b'\n', &mut line)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        if n == 0 {
            break;
        }
        let complete = line.ends_with(b"\n");
        let rec: Record = match serde_json::from_slice(&line) {
            Ok(r) => r,
            Err(_) if !complete => break,
            Err(e) => {
                return Err(e).with_context(|| {
                    format!("{}: line {number} is not a log record", path.display())
                })
            }
        };
        if rec.step() > limit {
            break;
        }
        curves.add(&rec);
        kept = Kept {
            bytes: kept.bytes + n as u64,
            add_newline: !complete,
        };
    }
    Ok(kept)
}

/// Cut the log after what is kept and leave `file` at its end, for appending.
fn cut(file: &mut File, kept: Kept) -> std::io::Result<()> {
    file.set_len(kept.bytes)?;
    file.seek(SeekFrom::End(0))?;
    if kept.add_newline {
        file.write_all(b"\n")?;
    }
    file.sync_all()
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
        let scan_text = |text: &str, limit: u64| {
            let mut curves = Curves::default();
            scan(p, text.as_bytes(), limit, &mut curves)
        };
        let lines = [step(1), step(2), step(3)].map(|l| l + "\n");
        let full = lines.concat();
        let len = |n: usize| lines[..n].concat().len() as u64;
        let kept = |bytes: u64, add_newline: bool| Kept { bytes, add_newline };
        assert_eq!(scan_text(&full, 2).unwrap(), kept(len(2), false));
        assert_eq!(scan_text(&full, 10).unwrap(), kept(len(3), false));
        // Cut inside the third record: dropped; cut just before its
        // newline: kept, and given one.
        let cut = &full[..full.len() - 5];
        assert_eq!(scan_text(cut, 10).unwrap(), kept(len(2), false));
        let no_newline = &full[..full.len() - 1];
        assert_eq!(scan_text(no_newline, 10).unwrap(), kept(len(3) - 1, true));
        let bad_middle = format!("{}\n{{\"step\": \n{}\n", step(1), step(3));
        let e = scan_text(&bad_middle, 10).unwrap_err();
        assert!(format!("{e:#}").contains("line 2"), "{e:#}");
    }

    #[test]
    fn non_finite_values_are_read_back() {
        let terms: BTreeMap<String, f64> =
            [("a", f64::INFINITY), ("b", f64::NEG_INFINITY), ("c", 0.5)]
                .map(|(k, v)| (k.to_string(), v))
                .into();
        let line = serde_json::to_string(&Record::Step(StepRecord {
            step: 7,
            loss: f64::NAN,
            terms,
            lr: 1e-3,
            seconds: 0.1,
            skipped: true,
        }))
        .unwrap();
        assert!(line.contains(r#""loss":"NaN""#), "{line}");
        let Record::Step(s) = serde_json::from_str(&line).unwrap() else {
            panic!("{line} read back as another record");
        };
        assert!(s.loss.is_nan() && s.skipped);
        assert_eq!(s.terms["a"], f64::INFINITY);
        assert_eq!(s.terms["b"], f64::NEG_INFINITY);
        assert_eq!(s.terms["c"], 0.5);
        let mut curves = Curves::default();
        let text = line + "\n";
        let kept = scan(Path::new("log.jsonl"), text.as_bytes(), 10, &mut curves).unwrap();
        assert_eq!(kept.bytes, text.len() as u64);
    }

    #[test]
    fn resuming_cuts_the_log_after_the_step_and_appends_on_a_new_line() {
        let dir = std::env::temp_dir().join(format!("log-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let step = |s: u64| {
            Record::Step(StepRecord {
                step: s,
                loss: s as f64,
                terms: BTreeMap::new(),
                lr: 1e-3,
                seconds: 0.1,
                skipped: false,
            })
        };
        let line = |s: u64| serde_json::to_string(&step(s)).unwrap();
        let path = dir.join("log.jsonl");
        let read = || std::fs::read_to_string(&path).unwrap();

        std::fs::write(&path, format!("{}\n{}\n{}\n", line(1), line(2), line(3))).unwrap();
        let mut log = Log::open(&dir, Some(2)).unwrap();
        log.push(step(3)).unwrap();
        assert_eq!(read(), format!("{}\n{}\n{}\n", line(1), line(2), line(3)));

        // A last record whose newline a kill cut off is kept, on its own line.
        std::fs::write(&path, format!("{}\n{}", line(1), line(2))).unwrap();
        let mut log = Log::open(&dir, Some(5)).unwrap();
        log.push(step(3)).unwrap();
        assert_eq!(read(), format!("{}\n{}\n{}\n", line(1), line(2), line(3)));

        // A fresh run starts an empty log.
        Log::open(&dir, None).unwrap();
        assert_eq!(read(), "");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
