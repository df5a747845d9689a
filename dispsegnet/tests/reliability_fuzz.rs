//! Readers under random input: thousands of random and mutated byte strings
//! fed to the safetensors checkpoint reader (and, where it accepts them, to
//! loading a module and Adam from them), to the PNG readers, and, written
//! into data folders, to the KITTI and Cityscapes readers. None may panic;
//! every refusal must name the file. A tally of outcomes shows that the
//! mutations reach past the first check (some files still load).
//!
//! The generator is seeded (`SEED`), so a failure reproduces; proptest
//! shrinks it to a small case.

mod support;

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use autograd::Var;
use dispsegnet::data::png_io::{read_disparity, read_gray16, read_gray8, read_rgb8};
use dispsegnet::data::png_io::{write_gray16, write_gray8, write_rgb8};
use dispsegnet::data::{CityscapesDataset, DataError, Dataset, KittiDataset, Split};
use layers::checkpoint::Checkpoint;
use layers::{impl_module, Adam, BatchNorm2d, Conv2d, Module};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::TestRunner;
use support::mutate::{apply, edit_header, edits, fix_png_crcs, header_edit, Edit};
use support::{temp_dir, tiny_kitti};
use tensor::{DType, Rng, Tensor};

const SEED: u64 = 0x0009_f022;

fn runner(cases: u32) -> TestRunner {
    support::mutate::runner(cases, SEED)
}

/// Outcomes by kind, printed and checked for variety (in a `RefCell`:
/// proptest's test closures are `Fn`).
#[derive(Default, Debug)]
struct Tally(RefCell<BTreeMap<String, usize>>);

impl Tally {
    fn add(&self, kind: impl Into<String>) {
        *self.0.borrow_mut().entry(kind.into()).or_default() += 1;
    }
    fn count(&self, kind: &str) -> usize {
        self.0.borrow().get(kind).copied().unwrap_or(0)
    }
    fn any(&self, prefix: &str) -> bool {
        self.0.borrow().keys().any(|k| k.starts_with(prefix))
    }
}

// ---------------------------------------------------------------- safetensors

struct Stem {
    conv: Conv2d,
    bn: BatchNorm2d,
}
impl_module!(Stem { conv, bn });

fn stem() -> Stem {
    let mut rng = Rng::new(3);
    Stem {
        conv: Conv2d::new(3, 4, 3, 1, 1, 1, true, &mut rng),
        bn: BatchNorm2d::new(4),
    }
}

/// A checkpoint with weights, batch-norm statistics, Adam's state after one
/// step and user metadata, as bytes.
fn valid_checkpoint(dir: &Path) -> Vec<u8> {
    let m = stem();
    let mut adam = Adam::new(m.named_params(), 0.01);
    let x = Tensor::randn(&[2, 3, 5, 4], 0.0, 1.0, DType::F32, &mut Rng::new(4));
    m.bn.forward(&m.conv.forward(&Var::constant(x)))
        .square()
        .mean_all()
        .backward()
        .unwrap();
    adam.step();
    let path = dir.join("valid.safetensors");
    let meta = BTreeMap::from([("step".to_string(), "1".to_string())]);
    layers::checkpoint::save(&path, &m, Some(&adam), &meta).unwrap();
    std::fs::read(path).unwrap()
}

/// What the reader made of one file; panics propagate (and fail the test).
fn read_checkpoint(bytes: &[u8], tally: &Tally) -> Result<(), TestCaseError> {
    match Checkpoint::from_bytes("fuzz.safetensors", bytes) {
        Err(e) => {
            prop_assert!(e.to_string().contains("fuzz.safetensors"), "{e}");
            tally.add("refused when read");
        }
        Ok(c) => {
            let m = stem();
            let strict = c.load_module(&m, true);
            let _ = c.load_module(&stem(), false);
            let mut adam = Adam::new(m.named_params(), 0.01);
            let opt = c.load_optimizer(&mut adam);
            for r in [strict.as_ref().err(), opt.as_ref().err()]
                .into_iter()
                .flatten()
            {
                prop_assert!(r.to_string().contains("fuzz.safetensors"), "{r}");
            }
            tally.add(match (strict.is_ok(), opt.is_ok()) {
                (true, true) => "loaded",
                _ => "read, refused when loaded",
            });
        }
    }
    Ok(())
}

#[test]
fn checkpoint_reader_never_panics() {
    let dir = temp_dir("fuzz-ckpt");
    let valid = valid_checkpoint(&dir);
    let header_end = 8 + u64::from_le_bytes(valid[..8].try_into().unwrap()) as usize;
    let t0 = std::time::Instant::now();
    let tally = Tally::default();

    runner(2000)
        .run(&edits(), |e: Vec<Edit>| {
            read_checkpoint(&apply(&valid, &e, header_end), &tally)
        })
        .unwrap();
    runner(1000)
        .run(&prop::collection::vec(header_edit(), 1..=3), |e| {
            read_checkpoint(&edit_header(&valid, &e), &tally)
        })
        .unwrap();
    // Random bytes, half behind a plausible length prefix and '{'.
    let random = (prop::collection::vec(any::<u8>(), 0..400), any::<bool>());
    runner(1000)
        .run(&random, |(mut b, framed)| {
            if framed {
                let mut f = (b.len() as u64 + 1).to_le_bytes().to_vec();
                f.push(b'{');
                f.append(&mut b);
                b = f;
            }
            read_checkpoint(&b, &tally)
        })
        .unwrap();
    eprintln!(
        "safetensors: 4000 cases in {:.1} s: {:?}",
        t0.elapsed().as_secs_f64(),
        tally
    );
    for kind in ["refused when read", "read, refused when loaded", "loaded"] {
        assert!(tally.count(kind) > 0, "no case was {kind}: {tally:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------- PNG

/// Valid PNGs of each pixel format the readers meet.
fn valid_pngs(dir: &Path) -> Vec<Vec<u8>> {
    let p = dir.join("seed.png");
    let ramp = |n: usize| (0..n).map(|i| (i * 37 % 251) as u8).collect::<Vec<u8>>();
    let mut out = Vec::new();
    write_rgb8(&p, &ramp(3 * 16 * 8), 16, 8).unwrap();
    out.push(std::fs::read(&p).unwrap());
    write_gray8(&p, &ramp(12 * 7), 12, 7).unwrap();
    out.push(std::fs::read(&p).unwrap());
    let deep: Vec<u16> = (0..9 * 5).map(|i| (i * 1499) as u16).collect();
    write_gray16(&p, &deep, 9, 5).unwrap();
    out.push(std::fs::read(&p).unwrap());
    image::RgbaImage::from_raw(6, 4, ramp(6 * 4 * 4))
        .unwrap()
        .save(&p)
        .unwrap();
    out.push(std::fs::read(&p).unwrap());
    out
}

fn kind(e: &DataError) -> &'static str {
    match e {
        DataError::NotPng { .. } => "not a PNG",
        DataError::Decode { .. } => "unreadable PNG",
        DataError::WrongDepth { .. } => "wrong pixel format",
        DataError::Io { .. } => "I/O",
        _ => "other",
    }
}

fn read_pngs(path: &Path, bytes: &[u8], tally: &Tally) -> Result<(), TestCaseError> {
    std::fs::write(path, bytes).unwrap();
    let name = path.file_name().unwrap().to_str().unwrap();
    let results = [
        read_rgb8(path).map(|_| ()),
        read_gray8(path).map(|_| ()),
        read_gray16(path).map(|_| ()),
        read_disparity(path).map(|_| ()),
    ];
    for r in results {
        match r {
            Ok(()) => tally.add("read"),
            Err(e) => {
                prop_assert!(e.to_string().contains(name), "{e}");
                tally.add(kind(&e));
            }
        }
    }
    Ok(())
}

#[test]
fn png_readers_never_panic() {
    let dir = temp_dir("fuzz-png");
    let seeds = valid_pngs(&dir);
    let path = dir.join("fuzz.png");
    let t0 = std::time::Instant::now();
    let tally = Tally::default();
    // IHDR ends at byte 33: widths, heights, depths and colour types.
    let mutated = (any::<Index>(), edits(), any::<bool>());
    runner(1000)
        .run(&mutated, |(which, e, fix)| {
            let mut b = apply(&seeds[which.index(seeds.len())], &e, 33);
            if fix {
                fix_png_crcs(&mut b);
            }
            read_pngs(&path, &b, &tally)
        })
        .unwrap();
    let random = (prop::collection::vec(any::<u8>(), 0..300), any::<bool>());
    runner(500)
        .run(&random, |(b, signed)| {
            let mut bytes = Vec::new();
            if signed {
                bytes.extend([0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a]);
            }
            bytes.extend(b);
            read_pngs(&path, &bytes, &tally)
        })
        .unwrap();
    eprintln!(
        "PNG: 1500 cases x 4 readers in {:.1} s: {:?}",
        t0.elapsed().as_secs_f64(),
        tally
    );
    for k in ["read", "not a PNG", "unreadable PNG", "wrong pixel format"] {
        assert!(tally.count(k) > 0, "no case gave '{k}': {tally:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------- data sets

/// What happens to one file of a data folder.
#[derive(Debug, Clone)]
enum Damage {
    Mutate(Vec<Edit>, bool),
    Remove,
    Folder,
    Empty,
    /// A mutated copy beside it, under another name.
    Stray(Vec<Edit>),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        6 => (edits(), any::<bool>()).prop_map(|(e, fix)| Damage::Mutate(e, fix)),
        1 => Just(Damage::Remove),
        1 => Just(Damage::Folder),
        1 => Just(Damage::Empty),
        1 => edits().prop_map(Damage::Stray),
    ]
}

/// Every file under `root`.
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    support::snapshot(root)
}

/// Put `root` back as `pristine` (and nothing more).
fn restore(root: &Path, pristine: &BTreeMap<PathBuf, Vec<u8>>) {
    for p in files(root).keys() {
        if !pristine.contains_key(p) {
            std::fs::remove_file(p).unwrap();
        }
    }
    for (p, bytes) in pristine {
        if p.is_dir() {
            std::fs::remove_dir_all(p).unwrap();
        }
        std::fs::write(p, bytes).unwrap();
    }
}

fn damage_one(p: &Path, original: &[u8], d: &Damage) {
    match d {
        Damage::Mutate(e, fix) => {
            let mut b = apply(original, e, 33);
            if *fix {
                fix_png_crcs(&mut b);
            }
            std::fs::write(p, b).unwrap();
        }
        Damage::Remove => std::fs::remove_file(p).unwrap(),
        Damage::Folder => {
            std::fs::remove_file(p).unwrap();
            std::fs::create_dir(p).unwrap();
        }
        Damage::Empty => std::fs::write(p, b"").unwrap(),
        Damage::Stray(e) => {
            let name = format!("zz{}", p.file_name().unwrap().to_str().unwrap());
            std::fs::write(p.with_file_name(name), apply(original, e, 33)).unwrap();
        }
    }
}

/// Open a data set under `root` and read every pair; errors are tallied
/// by kind, and each must name the file or folder it is about (a path
/// under `root`).
fn read_all(
    root: &Path,
    open: impl Fn() -> Result<Box<dyn Dataset>, DataError>,
    tally: &Tally,
) -> Result<(), TestCaseError> {
    let names_a_file = |e: &DataError| e.to_string().contains(&root.display().to_string());
    match open() {
        Err(e) => {
            prop_assert!(
                names_a_file(&e),
                "names no file under {}: {e}",
                root.display()
            );
            tally.add(format!("open: {}", kind(&e)))
        }
        Ok(ds) => {
            for i in 0..ds.len() {
                match ds.get(i) {
                    Ok(_) => tally.add("pair read"),
                    Err(e) => {
                        prop_assert!(
                            names_a_file(&e),
                            "names no file under {}: {e}",
                            root.display()
                        );
                        tally.add(format!("pair: {}", kind(&e)))
                    }
                }
            }
        }
    }
    Ok(())
}

fn fuzz_folder(
    root: &Path,
    cases: u32,
    open: impl Fn() -> Result<Box<dyn Dataset>, DataError>,
) -> Tally {
    let pristine = files(root);
    let names: Vec<PathBuf> = pristine.keys().cloned().collect();
    let tally = Tally::default();
    runner(cases)
        .run(
            &prop::collection::vec((any::<Index>(), damage()), 1..=2),
            |damages| {
                for (which, d) in &damages {
                    let p = &names[which.index(names.len())];
                    if p.is_file() {
                        damage_one(p, &pristine[p], d);
                    }
                }
                let checked = read_all(root, &open, &tally);
                restore(root, &pristine);
                checked
            },
        )
        .unwrap();
    tally
}

fn cityscapes(root: &Path) {
    let ramp = |n: usize| (0..n).map(|i| (i * 13 % 256) as u8).collect::<Vec<u8>>();
    for stem in ["aachen_000000_000019", "aachen_000001_000019"] {
        let at = |kind: &str, suffix: &str| {
            root.join(format!("{kind}/train/aachen/{stem}_{suffix}.png"))
        };
        write_rgb8(&at("leftImg8bit", "leftImg8bit"), &ramp(3 * 128), 16, 8).unwrap();
        write_rgb8(&at("rightImg8bit", "rightImg8bit"), &ramp(3 * 128), 16, 8).unwrap();
        // Label ids 0..=33 (the Cityscapes ids).
        let ids: Vec<u8> = (0..128).map(|i| (i % 34) as u8).collect();
        write_gray8(&at("gtFine", "gtFine_labelIds"), &ids, 16, 8).unwrap();
    }
}

#[test]
fn data_set_readers_never_panic() {
    let dir = temp_dir("fuzz-data");
    let t0 = std::time::Instant::now();
    let kitti = dir.join("kitti");
    tiny_kitti(&kitti, 2, 8, 16);
    let k = kitti.clone();
    let tk = fuzz_folder(&kitti, 300, || {
        KittiDataset::open(&k, Split::All).map(|d| Box::new(d) as Box<dyn Dataset>)
    });
    let cs = dir.join("cityscapes");
    cityscapes(&cs);
    let c = cs.clone();
    let tc = fuzz_folder(&cs, 200, || {
        CityscapesDataset::open(&c, "train").map(|d| Box::new(d) as Box<dyn Dataset>)
    });
    eprintln!(
        "data sets: 300 KITTI + 200 Cityscapes cases in {:.1} s:\n  KITTI {:?}\n  Cityscapes {:?}",
        t0.elapsed().as_secs_f64(),
        tk,
        tc
    );
    for t in [&tk, &tc] {
        assert!(t.count("pair read") > 0, "{t:?}");
        assert!(t.any("open:"), "{t:?}");
        assert!(t.any("pair: "), "{t:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
