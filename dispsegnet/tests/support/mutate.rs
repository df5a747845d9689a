//! Byte mutations of valid files for the property tests: bit flips, byte
//! overwrites, big-endian words (lengths, widths), insertions, deletions,
//! truncations; positions drawn either anywhere or within the first
//! `focus` bytes, where a format keeps its structure (a safetensors header,
//! a PNG's IHDR). PNG chunk checksums can be recomputed afterwards, so that
//! a mutation reaches the decoder instead of stopping at the CRC.

use proptest::collection::vec;
use proptest::prelude::*;
use proptest::sample::Index;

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
