//! The papers' reference numbers against the papers, `vln table` and `vln ablate`.
//!
//! The expected numbers and layouts below were read off the seed texts by hand; they are not
//! derived from the JSON under test.

use crate::support::*;
use std::path::{Path, PathBuf};
use vln::report::paper::{self, match_row, PaperTable, ReferencePaper, VariantRun};
use vln::run::ablate::{load_ablation, variant_config, AblationConfig, Base};

fn reference() -> Vec<ReferencePaper> {
    paper::load_dir(&repo_root().join("results/reference")).expect("reference JSON loads")
}

fn table<'a>(papers: &'a [ReferencePaper], id: &str) -> &'a PaperTable {
    papers.iter().flat_map(|p| &p.tables).find(|t| t.id == id).unwrap_or_else(|| panic!("no table {id}"))
}

const NAV5: &[&str] = &["TL", "NE", "OSR", "SR", "SPL"];
const N4: &[&str] = &["NE", "OSR", "SR", "SPL"];

/// (table id, rows, [(split, metrics)]).
type Layout = (&'static str, usize, Vec<(&'static str, Vec<&'static str>)>);
/// (table, row index, method, split, metric, value as printed; None for a dash).
type SpotCheck = (&'static str, usize, &'static str, &'static str, &'static str, Option<f64>);

/// Every table of the five papers.
fn expected_layouts() -> Vec<Layout> {
    let nav = |s: &'static str| (s, NAV5.to_vec());
    vec![
        ("fild-nav/1", 12, vec![nav("val_seen"), nav("val_unseen"), nav("test")]),
        ("fild-nav/2", 4, vec![nav("val_seen"), nav("val_unseen")]),
        ("fild-nav/3", 2, vec![("val_unseen", vec!["delta", "open", "d_C", "d_H"])]),
        ("mv-topo/I", 0, vec![nav("val_seen"), nav("val_unseen")]),
        ("mv-topo/II", 3, vec![nav("val_seen"), nav("val_unseen")]),
        ("mv-topo/III", 0, vec![nav("val_seen"), nav("val_unseen")]),
        ("ovl-map/I", 5, vec![("val_seen", vec!["SR", "SPL", "nDTW", "TL", "NE"]), ("val_unseen", vec!["SR", "SPL", "nDTW", "TL", "NE"])]),
        ("ovl-map/II", 8, vec![nav("val_seen"), nav("val_unseen"), nav("test")]),
        ("ovl-map/III", 3, vec![nav("val_unseen")]),
        ("ovl-map/IV", 3, vec![nav("val_unseen")]),
        ("ovl-map/V", 3, vec![nav("val_unseen")]),
        ("smart/1", 4, vec![("all", vec!["nodes_total", "edges_per_scene", "nodes_per_scene", "edge_length", "edges_per_node"])]),
        ("smart/2", 6, vec![("all", vec!["ESR"])]),
        ("smart/3", 7, vec![("val_unseen", vec!["TL", "NE", "nDTW", "OSR", "SR", "SPL"]), nav("test")]),
        ("monovln/1", 4, vec![("val_unseen", N4.to_vec())]),
        ("monovln/2", 9, vec![("val_unseen", N4.to_vec()), ("test", N4.to_vec())]),
        ("monovln/3", 8, vec![("val_unseen", vec!["NE", "OSR", "SR", "SPL", "sDTW"])]),
        ("monovln/4", 3, vec![("val_unseen", N4.to_vec())]),
        ("monovln/5", 6, vec![("val_unseen", vec!["NE", "OSR", "SR", "SPL", "steps"])]),
        ("monovln/6", 2, vec![("all", vec!["backbone_ms", "waypoint_ms", "view_ms", "planner_ms", "total_ms"])]),
    ]
}

#[test]
fn every_table_and_every_row_has_the_papers_columns() {
    let papers = reference();
    let expected = expected_layouts();
    let ids: Vec<&str> = papers.iter().flat_map(|p| &p.tables).map(|t| t.id.as_str()).collect();
    assert_eq!(ids.len(), expected.len(), "tables: {ids:?}");
    for (id, rows, splits) in &expected {
        let t = table(&papers, id);
        assert_eq!(t.rows.len(), *rows, "{id} rows");
        let have: Vec<(&str, Vec<&str>)> = t.splits.iter().map(|s| (s.split.as_str(), s.metrics.iter().map(|m| m.as_str()).collect())).collect();
        assert_eq!(&have, splits, "{id} splits and metric order");
        for (i, r) in t.rows.iter().enumerate() {
            let row_splits: Vec<&str> = r.values.keys().map(|k| k.as_str()).collect();
            let mut want_splits: Vec<&str> = splits.iter().map(|(s, _)| *s).collect();
            want_splits.sort();
            assert_eq!(row_splits, want_splits, "{id} row {i} ({}) splits", r.method);
            for (s, metrics) in splits {
                let mut got: Vec<&str> = r.values[*s].keys().map(|k| k.as_str()).collect();
                let mut want = metrics.clone();
                got.sort();
                want.sort();
                assert_eq!(got, want, "{id} row {i} ({}) {s} metrics", r.method);
            }
            for k in r.settings.keys() {
                assert!(t.columns.iter().any(|c| &c.key == k), "{id} row {i}: setting {k} is not a column");
            }
            for k in r.uncertain.keys() {
                let (s, m) = k.split_once('/').expect("split/metric");
                assert!(r.values.get(s).is_some_and(|v| v.contains_key(m)), "{id} row {i}: uncertain {k} names no cell");
            }
        }
        // The tables without numbers say why.
        if *rows == 0 {
            assert!(t.notes.iter().any(|n| n.contains("not in the seed text")), "{id}: {:?}", t.notes);
        }
    }
    // Numbers per paper, counted off the papers (cells minus dashes and blanks).
    let count = |name: &str| -> usize {
        let p = paper::find_paper(&papers, name).unwrap();
        p.tables.iter().flat_map(|t| &t.rows).flat_map(|r| r.values.values()).flat_map(|m| m.values()).filter(|v| v.is_some()).count()
    };
    assert_eq!(count("fild-nav"), 180 - 12 + 40 + 8);
    assert_eq!(count("mv-topo"), 30 - 2);
    assert_eq!(count("ovl-map"), 50 + (120 - 7) + 15 + 15 + 15);
    assert_eq!(count("smart"), 20 + 6 + (77 - 20));
    assert_eq!(count("monovln"), 16 + (72 - 4) + (40 - 6) + 12 + 30 + 10);
}

const SPOT_CHECKS: &[SpotCheck] = &[
    ("fild-nav/1", 0, "Seq2Seq", "val_seen", "TL", Some(9.26)),
    ("fild-nav/1", 1, "LAW", "test", "SR", None),
    ("fild-nav/1", 2, "CMTP", "val_seen", "TL", None),
    ("fild-nav/1", 9, "MV-Topo", "val_seen", "SR", Some(65.5)),
    ("fild-nav/1", 9, "MV-Topo", "test", "TL", Some(12.71)),
    ("fild-nav/1", 11, "FILD-Nav", "val_unseen", "OSR", Some(72.0)),
    ("fild-nav/1", 11, "FILD-Nav", "val_seen", "NE", Some(3.88)),
    ("fild-nav/2", 1, "landmarks in waypoints", "val_unseen", "SPL", Some(39.0)),
    ("fild-nav/2", 3, "landmarks in waypoints and nodes", "val_seen", "OSR", Some(79.0)),
    ("fild-nav/2", 3, "landmarks in waypoints and nodes", "val_seen", "NE", Some(3.80)),
    ("fild-nav/3", 0, "RGB-D", "val_unseen", "d_H", Some(2.01)),
    ("fild-nav/3", 1, "RGB-D + landmarks", "val_unseen", "open", Some(84.05)),
    ("mv-topo/II", 0, "rgb+depth", "val_seen", "NE", Some(3.94)),
    ("mv-topo/II", 0, "rgb+depth", "val_unseen", "TL", None),
    ("mv-topo/II", 1, "early fusion", "val_unseen", "TL", Some(12.49)),
    ("mv-topo/II", 2, "late fusion", "val_seen", "SR", Some(65.6)),
    ("mv-topo/II", 2, "late fusion", "val_unseen", "SR", Some(57.5)),
    ("ovl-map/I", 3, "HCM", "val_unseen", "TL", Some(14.06)),
    ("ovl-map/I", 4, "OVL-MAP", "val_seen", "nDTW", Some(39.0)),
    ("ovl-map/II", 0, "SASRA", "val_seen", "OSR", None),
    ("ovl-map/II", 5, "Safe-VLN", "val_seen", "OSR", Some(79.0)),
    ("ovl-map/II", 7, "OVL-MAP", "test", "TL", Some(11.64)),
    ("ovl-map/III", 0, "OVL-MAP", "val_unseen", "NE", Some(9.11)),
    ("ovl-map/III", 1, "OVL-MAP", "val_unseen", "SPL", Some(22.0)),
    ("ovl-map/IV", 1, "Multi-Granularity map", "val_unseen", "OSR", Some(49.9)),
    ("ovl-map/V", 2, "25×25", "val_unseen", "SPL", Some(51.32)),
    ("smart/1", 0, "MP3D", "all", "nodes_total", Some(10559.0)),
    ("smart/1", 2, "I_pano", "all", "edge_length", Some(2.35)),
    ("smart/2", 3, "GPT-J-6B", "all", "ESR", Some(0.474)),
    ("smart/3", 1, "CMA+PM+DA+Aug", "test", "NE", Some(7.91)),
    ("smart/3", 4, "LAW", "test", "TL", None),
    ("smart/3", 6, "SMART", "val_unseen", "nDTW", Some(52.0)),
    ("monovln/1", 1, "+UAP", "val_unseen", "SR", Some(52.8)),
    ("monovln/2", 5, "NaVid", "test", "SR", None),
    ("monovln/2", 7, "g3D-LF", "test", "SPL", Some(32.2)),
    ("monovln/3", 1, "ETPNav", "val_unseen", "OSR", None),
    ("monovln/3", 7, "monoVLN", "val_unseen", "sDTW", Some(25.2)),
    ("monovln/4", 0, "(1) reconstruction only", "val_unseen", "NE", Some(5.98)),
    ("monovln/5", 2, "rotate 360", "val_unseen", "steps", Some(287.0)),
    ("monovln/6", 0, "RTX 4060", "all", "total_ms", Some(383.0)),
];

#[test]
fn spot_checks_against_the_papers() {
    let papers = reference();
    for (id, i, method, split, metric, want) in SPOT_CHECKS {
        let t = table(&papers, id);
        let r = &t.rows[*i];
        assert_eq!(r.method, *method, "{id} row {i}");
        assert_eq!(r.value(split, metric), *want, "{id} {method} {split} {metric}");
    }
    // At least one check per table that has numbers.
    for (id, rows, _) in expected_layouts() {
        assert!(rows == 0 || SPOT_CHECKS.iter().any(|c| c.0 == id), "no spot check for {id}");
    }
    // Check marks and switches where the paper prints them.
    let t = table(&papers, "ovl-map/III");
    assert_eq!(t.rows[0].settings["ovlmap"], paper::Setting::Check(false));
    assert_eq!(t.rows[2].settings["waypoint_prediction"], paper::Setting::Check(true));
    let t = table(&papers, "monovln/5");
    assert_eq!(t.rows.iter().filter(|r| r.settings["initial_rotation"] == paper::Setting::Check(true)).count(), 4);
    let t = table(&papers, "monovln/2");
    assert_eq!(t.rows.iter().filter(|r| r.settings["obs"] == paper::Setting::Text("P".into())).count(), 3);
    // Every comparison table marks the paper's own row.
    for p in &papers {
        for t in p.tables.iter().filter(|t| t.kind == paper::TableKind::Comparison && !t.rows.is_empty()) {
            assert_eq!(t.rows.iter().filter(|r| r.ours).count(), 1, "{}", t.id);
        }
    }
}

fn ablation_config(dir: &Path, base: &Path, extra: &str, variants: &str) -> PathBuf {
    let text = format!("name = \"abl\"\nbase = \"{}\"\n{extra}\n[output]\ndir = \"{}\"\n\n{variants}", base.display(), dir.join("ablations").display());
    let path = dir.join("ablation.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn ablation_dir(stdout: &str) -> PathBuf {
    PathBuf::from(stdout.rsplit("ablation in ").next().unwrap().trim())
}

#[test]
fn ablate_runs_every_variant_and_lays_them_beside_the_paper() {
    let t = tempfile::tempdir().unwrap();
    let base = eval_config(t.path(), "base", "oracle", "");
    let variants = r#"
[[variants]]
name = "near"
row = 4
set = { "agent.stop_distance" = 0.3 }

[[variants]]
name = "far"
row = "no landmarks"
set = { "agent.stop_distance" = 2.9, "metrics.max_steps" = 400 }

[[variants]]
name = "random"
[variants.set.agent]
name = "random"
forward = 0.6
stop = 0.1
"#;
    let cfg = ablation_config(t.path(), &base, "paper = \"fild-nav\"\ntable = \"II\"", variants);
    let out = vln_ok(&["ablate", "--config", cfg.to_str().unwrap(), "-q", "--threads", "2"]);
    let dir = ablation_dir(&out);
    let a = load_ablation(&dir).unwrap();
    assert_eq!(a.variants.iter().map(|v| v.name.as_str()).collect::<Vec<_>>(), ["near", "far", "random"]);
    assert_eq!((a.paper.as_deref(), a.table.as_deref()), (Some("FILD-Nav"), Some("2")));
    for v in &a.variants {
        assert!(v.run_dir.join("summary.json").exists(), "{}", v.run_dir.display());
        assert_eq!(v.summary.name, format!("abl-{}", v.name));
    }
    let ne = |i: usize| a.variants[i].summary.rows[0].summary.ne;
    assert!(ne(0) < ne(1), "the oracle stops nearer with the smaller stop distance: {} vs {}", ne(0), ne(1));
    assert_eq!(a.variants[2].summary.agent, "random");
    assert_eq!(a.variants[1].config["metrics"]["max_steps"].as_integer(), Some(400));

    // Its own table: one row per variant, a column per switched option, metrics per split.
    let own = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(own.contains("stop_distance") && own.contains("| near") && own.contains("Val Unseen SR"), "{own}");
    assert!(dir.join("table.tex").exists() && dir.join("paper.tex").exists());
    // Beside the paper: the reported row, then the variant standing for it, then the difference.
    let beside = std::fs::read_to_string(dir.join("paper.md")).unwrap();
    let lines: Vec<&str> = beside.lines().collect();
    let at = |s: &str| lines.iter().position(|l| l.contains(s)).unwrap_or_else(|| panic!("{s} missing:\n{beside}"));
    assert_eq!(at("this run: far"), at("reported: no landmarks") + 1);
    assert_eq!(at("this run: near"), at("reported: landmarks in waypoints and nodes") + 1);
    assert!(beside.contains("random (no paper row)"), "{beside}");
    assert!(beside.contains("NOT A REPRODUCTION") && beside.contains("synthetic episodes"), "{beside}");
    // The run has only val_unseen: the val_seen cells are dashes, and the table says so.
    assert!(beside.contains("no r2r-ce val_seen results"), "{beside}");

    // `vln table` lays the same ablation beside the paper again, in LaTeX too.
    let tex = vln_ok(&["table", "--run", dir.to_str().unwrap(), "--format", "tex"]);
    assert!(tex.contains("\\begin{table}") && tex.contains("this run: near"), "{tex}");

    // Each variant against the first, paired over the same episodes: the random agent loses
    // successes the oracle had, and its interval excludes 0.
    let random: Vec<_> = a.differences.iter().filter(|d| d.variant == "random" && d.base == "near").collect();
    assert_eq!(random.len(), 2, "{:?}", a.differences);
    let r2r = random.iter().find(|d| d.dataset == "r2r-ce").unwrap();
    assert_eq!(r2r.episodes, 8);
    let sr = &r2r.metrics["SR"];
    assert!(sr.mean < 0.0 && sr.ci95[1] < 0.0 && r2r.lost > 0, "{r2r:?}");
    let diff = std::fs::read_to_string(dir.join("differences.md")).unwrap();
    assert!(diff.contains("minus `near`") && diff.contains("| random"), "{diff}");
}

#[test]
fn ablate_rejects_an_unknown_override_key_naming_variant_and_key() {
    let t = tempfile::tempdir().unwrap();
    let base = eval_config(t.path(), "base", "oracle", "");
    let cfg = ablation_config(
        t.path(),
        &base,
        "",
        "[[variants]]\nname = \"fine\"\n\n[[variants]]\nname = \"typo\"\nset = { \"metrics.max_step\" = 300 }\n",
    );
    let (code, _, err) = vln(&["ablate", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("variant `typo`") && err.contains("metrics.max_step"), "{err}");
    assert!(!t.path().join("ablations").exists(), "nothing runs when a variant is bad");

    // An agent option the agent does not take: caught before any run, too.
    let cfg = ablation_config(t.path(), &base, "", "[[variants]]\nname = \"opt\"\nset = { \"agent.stop_distanse\" = 1.0 }\n");
    let (code, _, err) = vln(&["ablate", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("variant `opt`") && err.contains("stop_distanse"), "{err}");
    assert!(!t.path().join("ablations").exists());

    // An unknown paper table fails before the runs as well.
    let cfg = ablation_config(t.path(), &base, "paper = \"fild-nav\"\ntable = \"7\"", "[[variants]]\nname = \"a\"\n");
    let (code, _, err) = vln(&["ablate", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("no table `7`"), "{err}");
}

#[test]
fn table_lays_a_run_beside_a_comparison_table() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "oracle", "oracle", "");
    let out = vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    let run = PathBuf::from(out.rsplit("results in ").next().unwrap().trim());
    let md = vln_ok(&["table", "--run", run.to_str().unwrap(), "--paper", "fild-nav", "--format", "md"]);
    assert!(md.contains("FILD-Nav Table 1"), "{md}");
    for row in ["reported: Seq2Seq", "reported: ETPNav", "reported: FILD-Nav", "this run: oracle (oracle)", "difference vs FILD-Nav"] {
        assert!(md.contains(row), "{row}:\n{md}");
    }
    assert!(md.contains("NOT A REPRODUCTION") && md.contains("reference agent"), "{md}");
    let against = vln_ok(&["table", "--run", run.to_str().unwrap(), "--paper", "ovl-map", "--table", "II", "--against", "ETPNav", "--format", "md"]);
    assert!(against.contains("difference vs ETPNav") && against.contains("OVL-MAP Table II"), "{against}");
    let out_file = t.path().join("t.tex");
    vln_ok(&["table", "--run", run.to_str().unwrap(), "--paper", "monovln", "--table", "2", "--format", "tex", "--out", out_file.to_str().unwrap()]);
    assert!(std::fs::read_to_string(&out_file).unwrap().contains("\\caption{monoVLN Table 2"));
    // The oracle implements no paper: without --paper that is an error saying what to give.
    let (code, _, err) = vln(&["table", "--run", run.to_str().unwrap()]);
    assert_eq!(code, vln::exit_codes::USAGE);
    assert!(err.contains("--paper"), "{err}");
    // A paper table alone, and the list.
    assert!(vln_ok(&["table", "--paper", "smart", "--table", "2", "--format", "md"]).contains("GPT-J-6B"));
    assert!(vln_ok(&["table", "--list"]).contains("Table III"));
}

#[test]
fn example_ablation_configs_stand_for_the_papers_rows() {
    let papers = reference();
    for (file, paper_name, number, rows) in [
        ("configs/ablate_fild_table2.toml", "fild-nav", "2", vec![0, 1, 2, 3]),
        ("configs/ablate_mvtopo_table2.toml", "mv-topo", "II", vec![0, 1, 2]),
        ("configs/ablate_mvtopo_table3.toml", "mv-topo", "III", vec![]),
    ] {
        let path = repo_root().join(file);
        let cfg = AblationConfig::load(&path).unwrap();
        let p = paper::find_paper(&papers, cfg.paper.as_deref().unwrap()).unwrap();
        assert_eq!(p.paper.pipeline, paper_name);
        let t = paper::find_table(p, cfg.table.as_deref().unwrap()).unwrap();
        assert_eq!(t.number, number);
        // The base configs are other engineers' files; use them when present, else the
        // overrides alone give the options the rows are matched on.
        let mut rooted = cfg.clone();
        if let Base::Path(b) = &cfg.base {
            rooted.base = Base::Path(repo_root().join(b));
        }
        let base = rooted.base_table().ok();
        let mut matched = Vec::new();
        for v in &cfg.variants {
            let options = match &base {
                Some(b) => variant_config(b, &cfg, v, &path).unwrap_or_else(|e| panic!("{file}: {e}")).0.agent_options(),
                None => {
                    let mut t = toml::Table::new();
                    for (k, val) in vln::run::ablate::flatten_overrides(&v.set) {
                        vln::run::ablate::apply_override(&mut t, k.strip_prefix("agent.").unwrap(), val).unwrap();
                    }
                    t
                }
            };
            let summary = dummy_summary();
            matched.extend(match_row(t, &VariantRun { name: &v.name, agent_options: &options, row: None, summary: &summary }));
        }
        assert_eq!(matched, rows, "{file}");
    }
}

fn dummy_summary() -> vln::results::RunSummary {
    serde_json::from_value(serde_json::json!({
        "format_version": "1.0", "config_hash": "h", "name": "d", "agent": "x", "convention": "vlnce", "seed": 0, "threads": 1,
        "episodes_files": [], "data_sources": [], "models": [], "rows": [], "episodes_run": 0, "episodes_total": 0,
        "wall_seconds": 0.0, "episodes_per_second": 0.0, "vln_version": "0"
    }))
    .unwrap()
}
