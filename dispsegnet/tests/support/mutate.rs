//! Byte mutations of valid files for the property tests: bit flips, byte
//! overwrites, big-endian words (lengths, widths), insertions, deletions,
//! truncations; positions drawn either anywhere or within the first
//! `focus` bytes, where a format keeps its structure (a safetensors header,
//! a PNG's IHDR). PNG chunk checksums can be recomputed afterwards, so that
//! a mutation reaches the decoder instead of stopping at the CRC.

use proptest::collection::vec;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngSeed, TestRunner};
use serde_json::{json, Value};

/// A proptest runner of `cases` cases from a fixed seed (a failure
/// reproduces), without a persistence file.
pub fn runner(cases: u32, seed: u64) -> TestRunner {
    TestRunner::new(Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..Config::default()
    })
}

#[derive(Debug, Clone)]
pub enum Op {
    Flip(u8),
    Set(u8),
    Word(u32),
    Insert(Vec<u8>),
    Delete(usize),
    Truncate,
}

#[derive(Debug, Clone)]
pub struct Edit {
    pub op: Op,
    pub at: Index,
    /// Within the first `focus` bytes (else anywhere).
    pub focused: bool,
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => (0u8..8).prop_map(Op::Flip),
        2 => any::<u8>().prop_map(Op::Set),
        2 => prop_oneof![
            any::<u32>(),
            Just(0u32),
            Just(u32::MAX),
            Just(0x8000_0000),
            1u32..70_000
        ]
        .prop_map(Op::Word),
        1 => vec(any::<u8>(), 1..16).prop_map(Op::Insert),
        1 => (1usize..64).prop_map(Op::Delete),
        1 => Just(Op::Truncate),
    ]
}

/// One to four edits.
pub fn edits() -> impl Strategy<Value = Vec<Edit>> {
    vec(
        (op(), any::<Index>(), any::<bool>()).prop_map(|(op, at, focused)| Edit {
            op,
            at,
            focused,
        }),
        1..=4,
    )
}

/// `bytes` with `edits` applied in order.
pub fn apply(bytes: &[u8], edits: &[Edit], focus: usize) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for e in edits {
        let span = if e.focused {
            focus.min(b.len())
        } else {
            b.len()
        };
        if span == 0 {
            if let Op::Insert(x) = &e.op {
                b.extend_from_slice(x);
            }
            continue;
        }
        let at = e.at.index(span);
        match &e.op {
            Op::Flip(bit) => b[at] ^= 1 << bit,
            Op::Set(v) => b[at] = *v,
            Op::Word(w) => {
                for (k, x) in w.to_be_bytes().into_iter().enumerate() {
                    if let Some(slot) = b.get_mut(at + k) {
                        *slot = x;
                    }
                }
            }
            Op::Insert(x) => {
                b.splice(at..at, x.iter().copied());
            }
            Op::Delete(n) => {
                let end = (at + n).min(b.len());
                b.drain(at..end);
            }
            Op::Truncate => b.truncate(at),
        }
    }
    b
}

pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &x in bytes {
        c ^= x as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// Recompute the CRC of every whole chunk after the PNG signature (a chunk
/// whose length runs past the end is left as it is).
pub fn fix_png_crcs(b: &mut [u8]) {
    let mut i = 8;
    while i + 12 <= b.len() {
        let len = u32::from_be_bytes(b[i..i + 4].try_into().unwrap()) as usize;
        let Some(end) = (i + 8).checked_add(len).filter(|e| e + 4 <= b.len()) else {
            return;
        };
        let crc = crc32(&b[i + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        i = end + 4;
    }
}

// ------------------------------------------------ safetensors headers

/// A change to the JSON header: a leaf (number or string) replaced, or a
/// key removed; the length prefix is rewritten to fit.
#[derive(Debug, Clone)]
pub enum HeaderEdit {
    Leaf(Index, Value),
    DropKey(Index),
}

pub fn header_edit() -> impl Strategy<Value = HeaderEdit> {
    let value = prop_oneof![
        any::<u64>().prop_map(Value::from),
        Just(json!(0)),
        Just(json!(-1)),
        Just(json!(1.5)),
        Just(json!(u64::MAX)),
        Just(Value::Null),
        Just(json!([])),
        Just(json!([1u64 << 40, 1u64 << 40])),
        prop::sample::select(vec!["F32", "F64", "F16", "BF16", "I64", "BOOL", "U8", "XX"])
            .prop_map(Value::from),
        "[a-z.]{0,12}".prop_map(Value::from),
    ];
    prop_oneof![
        3 => (any::<Index>(), value).prop_map(|(i, v)| HeaderEdit::Leaf(i, v)),
        1 => any::<Index>().prop_map(HeaderEdit::DropKey),
    ]
}

fn count(v: &Value, objects: bool) -> usize {
    let inner = |it: &mut dyn Iterator<Item = &Value>| it.map(|x| count(x, objects)).sum::<usize>();
    match v {
        Value::Object(m) => usize::from(objects) + inner(&mut m.values()),
        Value::Array(a) => inner(&mut a.iter()),
        _ => usize::from(!objects),
    }
}

/// The `n`-th leaf (number, string, null…) in document order.
fn nth_leaf<'a>(v: &'a mut Value, n: &mut usize) -> Option<&'a mut Value> {
    match v {
        Value::Object(m) => m.values_mut().find_map(|x| nth_leaf(x, n)),
        Value::Array(a) => a.iter_mut().find_map(|x| nth_leaf(x, n)),
        leaf if *n == 0 => Some(leaf),
        _ => {
            *n -= 1;
            None
        }
    }
}

/// The `n`-th object in document order (the header itself is the first).
fn nth_object<'a>(
    v: &'a mut Value,
    n: &mut usize,
) -> Option<&'a mut serde_json::Map<String, Value>> {
    let Value::Object(m) = v else {
        return match v {
            Value::Array(a) => a.iter_mut().find_map(|x| nth_object(x, n)),
            _ => None,
        };
    };
    if *n == 0 {
        return Some(m);
    }
    *n -= 1;
    m.values_mut().find_map(|x| nth_object(x, n))
}

/// The file with its header edited (the data after it kept).
pub fn edit_header(bytes: &[u8], edits: &[HeaderEdit]) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    for e in edits {
        match e {
            HeaderEdit::Leaf(i, v) => {
                let mut k = i.index(count(&header, false).max(1));
                if let Some(leaf) = nth_leaf(&mut header, &mut k) {
                    *leaf = v.clone();
                }
            }
            HeaderEdit::DropKey(i) => {
                let mut k = i.index(count(&header, true).max(1));
                if let Some(m) = nth_object(&mut header, &mut k) {
                    if let Some(key) = m.keys().nth(i.index(m.len().max(1))).cloned() {
                        m.remove(&key);
                    }
                }
            }
        }
    }
    let text = serde_json::to_vec(&header).unwrap();
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend(text);
    out.extend_from_slice(&bytes[8 + n..]);
    out
}
