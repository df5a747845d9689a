//! The `audit` program as an auditor runs it: its table, its JSON, its
//! exit status (0 all passed, 1 a check failed, 2 bad usage).

mod support;

use std::process::{Command, Output};

use support::temp_dir;

fn audit(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_audit"))
        .args(args)
        .output()
        .expect("audit runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn the_tiny_model_passes_its_table_and_json() {
    let dir = temp_dir("audit-tiny");
    let json = dir.join("audit.json");
    let o = audit(&[
        "--preset",
        "tiny",
        "--terms",
        "ref.smoothness.left,segmentation.*",
        "--params",
        "refine.out.*,seg.classifier.*",
        "--json",
        json.to_str().unwrap(),
    ]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    // One row per input: each term into each output it reads, then each
    // parameter of the total loss.
    for row in [
        "term ref.smoothness.left",
        "disp.left",
        "embedding_lo.left",
        "term segmentation.right",
        "logits.right",
        "refine.out.weight",
        "seg.classifier.bias",
    ] {
        assert!(out.contains(row), "no '{row}' in\n{out}");
    }
    assert!(
        out.contains("max abs err") && out.contains("3 proj"),
        "{out}"
    );
    assert!(out.contains("passed: 4 checks of"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["passed"], true);
    assert_eq!(v["mode"], "fast");
    let total = v["checks"].as_array().unwrap().last().unwrap();
    assert_eq!(total["function"], "total loss");
    let names: Vec<&str> = total["report"]["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "seg.classifier.weight",
            "seg.classifier.bias",
            "refine.out.weight",
            "refine.out.bias"
        ]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_op_family_passes_in_full_mode_and_float32_is_measured() {
    let o = audit(&["op", "warp"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(
        out.contains("full mode") && out.contains("48 elem") && out.contains("24 elem"),
        "{out}"
    );
    let o = audit(&["op", "conv2d", "--precision", "f32"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(
        out.contains("float32 analytic gradients against float64"),
        "{out}"
    );
    assert!(out.contains("‖g32 − g64‖/‖g64‖"), "{out}");
}

#[test]
fn an_op_family_passes_to_second_order() {
    let o = audit(&["op", "warp", "--order", "2"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(
        out.contains("audit of op warp, second order")
            && out.contains("gradgradcheck")
            && out.contains("grad_output"),
        "{out}"
    );
    for args in [
        &["op", "warp", "--order", "3"][..],
        &["op", "warp", "--order", "2", "--precision", "f32"],
    ] {
        let o = audit(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
    assert!(
        stderr(&audit(&["op", "exp", "--order", "2", "--precision", "f32"]))
            .contains("--precision f32 compares first-order gradients only"),
    );
}

#[test]
fn a_wrong_gradient_fails_with_status_1() {
    // A tolerance no central difference meets stands in for a wrong rule.
    let o = audit(&[
        "op", "exp", "--rule", "pytorch", "--atol", "0", "--rtol", "1e-16",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stdout(&o));
    let out = stdout(&o);
    assert!(
        out.contains("FAIL") && out.contains("FAILED: 1 of 1 inputs"),
        "{out}"
    );
    assert!(
        out.contains("op exp → x (3x4): FAIL: ") && out.contains("worst at element"),
        "{out}"
    );
}

#[test]
fn bad_usage_is_status_2_naming_the_flag() {
    for (args, want) in [
        (
            &["op", "add", "--shape", "2x3", "--shape", "4"][..],
            "cannot take inputs of shapes 2x3, 4",
        ),
        (
            &["op", "add", "--shape", "2x3"][..],
            "op add takes 2 inputs (x like 2x3x4, y like 4)",
        ),
        (&["op", "nope"][..], "invalid value 'nope'"),
        (
            &["op", "exp", "--atol", "1e-8"][..],
            "--atol: the strict rule has no absolute tolerance",
        ),
        (
            &["--params", "nothing.*"][..],
            "--params 'nothing.*': matches none",
        ),
        (
            &["--terms", "ref.census"][..],
            "--terms 'ref.census': matches none",
        ),
        (&["--size", "16x16"][..], "--size 16x16"),
        (&["--terms", "", "--params", ""][..], "nothing to check"),
    ] {
        let o = audit(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
}
