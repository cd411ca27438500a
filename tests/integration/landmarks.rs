//! `vln landmarks esr`: SMART's landmark extractor scored on the bundled episodes.

use crate::support::*;

const VAL_UNSEEN: &str = "episodes/r2r-ce/val_unseen.mcap";

/// The ESR cell of the row for `file` in the Markdown table.
fn esr_of(out: &str, file: &str) -> f64 {
    let row = out.lines().find(|l| l.starts_with("| r2r-ce/val_unseen") && l.contains(file)).unwrap_or_else(|| panic!("no row for {file}:\n{out}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    // "", Episodes, Language, Instructions, Scored, ESR, ...
    cells[5].parse().unwrap_or_else(|e| panic!("ESR cell `{}`: {e}\n{row}", cells[5]))
}

#[test]
fn rules_esr_on_the_bundled_val_unseen() {
    let out = vln_ok(&["landmarks", "esr", "--episodes", VAL_UNSEEN]);
    assert!(out.contains(VAL_UNSEEN), "{out}");
    let esr = esr_of(&out, VAL_UNSEEN);
    assert!((0.0..=1.0).contains(&esr), "{esr}");
    // The paper's Table 2 beside it, marked as the paper's.
    assert!(out.contains("paper: GPT-3 (text-davinci-002)") && out.contains("0.837"), "{out}");
    assert!(out.contains("not comparable"), "{out}");

    // JSON: the same figure, and every instruction either scored or counted as not covered.
    let json: serde_json::Value = serde_json::from_str(&vln_ok(&["landmarks", "esr", "--episodes", VAL_UNSEEN, "--json"])).expect("JSON");
    let rows = json["rows"].as_array().expect("rows");
    assert!(!rows.is_empty());
    for r in rows {
        let n = r["instructions"].as_u64().unwrap();
        let parts = r["scored"].as_u64().unwrap() + r["not_covered"].as_u64().unwrap() + r["no_annotations"].as_u64().unwrap();
        assert_eq!(n, parts, "{r}");
        if r["language"] == "en-US" {
            let m = r["esr"]["mean"].as_f64().unwrap();
            assert!((m - esr).abs() < 5e-4, "{m} vs {esr}");
            let [lo, hi] = [r["esr"]["ci95"][0].as_f64().unwrap(), r["esr"]["ci95"][1].as_f64().unwrap()];
            assert!(lo <= m && m <= hi, "{lo} {m} {hi}");
            assert!(r["recall"]["mean"].as_f64().unwrap() >= m);
        }
    }

    // The annotations against themselves: 1 by construction.
    let own = vln_ok(&["landmarks", "esr", "--episodes", VAL_UNSEEN, "--extractor", "annotations"]);
    assert_eq!(esr_of(&own, VAL_UNSEEN), 1.0);
}

#[test]
fn hindi_instructions_are_not_covered_by_the_rules() {
    let file = "episodes/rxr-ce/val_unseen.mcap";
    let json: serde_json::Value = serde_json::from_str(&vln_ok(&["landmarks", "esr", "--episodes", file, "--json"])).expect("JSON");
    let rows = json["rows"].as_array().unwrap();
    let hi = rows.iter().find(|r| r["language"] == "hi-IN").expect("a hi-IN row");
    assert_eq!(hi["scored"], 0);
    assert_eq!(hi["not_covered"], hi["instructions"]);
    assert!(hi["not_covered"].as_u64().unwrap() > 0);
    assert!(hi["esr"].is_null(), "no ESR for a language nothing was scored in: {hi}");
}

#[test]
fn bad_inputs_fail_naming_them() {
    let (code, _, err) = vln(&["landmarks", "esr", "--episodes", "episodes/r2r-ce/no_such_split.mcap"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("no_such_split.mcap"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").unwrap();
    let (code, _, err) = vln(&["landmarks", "esr", "--episodes", junk.to_str().unwrap()]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("junk.mcap"), "{err}");

    let (code, _, err) = vln(&["landmarks", "esr", "--episodes", VAL_UNSEEN, "--extractor", "gpt3"]);
    assert_eq!(code, vln::exit_codes::USAGE, "{err}");
    assert!(err.contains("gpt3"), "{err}");
}
