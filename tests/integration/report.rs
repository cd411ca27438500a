//! `vln report`: the page of a graph agent's run holds a plot per episode over its scene's map
//! (with the graph), a sortable table and the distributions, and nothing it would fetch; an
//! unfinished run reports its finished episodes and says so; a comparison can be included;
//! a folder that is not a run, or a record with a malformed trace, is an error naming it. And the page in a real browser
//! (Debian's chromium, headless): it runs its script with no console error, a `#sort=` link
//! sorts the episode table, and a screenshot shows the plots.

use crate::support::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn report(run: &Path, extra: &[&str]) -> (PathBuf, String) {
    let out = run.join("report.html");
    let mut args = vec!["report", run.to_str().unwrap()];
    args.extend_from_slice(extra);
    let (code, _, err) = vln(&args);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("wrote") && err.contains("report.html"), "{err}");
    (out.clone(), std::fs::read_to_string(out).unwrap())
}

fn graph_run(dir: &Path) -> (PathBuf, Vec<vln::results::EpisodeRecord>) {
    eval_run(&write_eval_config(dir, "etp", &tiny_files(), "name = \"etpnav\"\nwaypoints = \"oracle\"\nplanner = \"oracle\"", ""), &[])
}

#[test]
fn a_graph_runs_page_unfinished_runs_comparisons_and_bad_folders() {
    let t = tempfile::tempdir().unwrap();
    let (run, recs) = graph_run(t.path());
    let (_, page) = report(&run, &[]);
    let n = recs.len();
    assert!(n >= 10);
    assert_eq!(page.matches("<figure class=\"ep\"").count(), n, "a plot per episode");
    assert_eq!(page.matches("<div class=\"map m").count(), n, "every plot lies on its scene's map");
    // one background per (scene, floor), not per plot
    let scenes: std::collections::BTreeSet<&str> = recs.iter().map(|r| r.scene_id.as_str()).collect();
    let backgrounds = page.matches("background-image: url(data:image/png;base64,").count();
    assert!(backgrounds >= scenes.len() && backgrounds < n, "{backgrounds} backgrounds for {} scenes", scenes.len());
    // the episode table: a row per episode, and the summary rows with intervals
    let table = &page[page.find("<table class=\"sortable\" id=\"episodes\">").unwrap()..];
    let table = &table[..table.find("</table>").unwrap()];
    assert_eq!(table.matches("<tr>").count(), n + 1);
    assert!(page.contains("r2r-ce/val_unseen") && page.contains(" ["), "summary with intervals");
    // graph layers: the oracle ETPNav has visited and ghost nodes at its last step
    let ghosts: usize = recs.iter().map(|r| r.agent["steps"].as_array().unwrap().last().unwrap()["ghosts"].as_array().unwrap().len()).sum();
    let nodes: usize = recs.iter().map(|r| r.agent["steps"].as_array().unwrap().last().unwrap()["nodes"].as_array().unwrap().len()).sum();
    let circles = page.matches("<circle").count();
    assert!(nodes > 0 && circles >= nodes + ghosts + n, "{circles} circles for {nodes} nodes, {ghosts} ghosts, {n} starts");
    assert!(page.contains("Navigation error") && page.contains("SR by path length"));
    // self-contained: no stylesheet, script or image is fetched
    for fetch in ["src=\"http", "href=\"http", "<link", "url(http", "@import"] {
        assert!(!page.contains(fetch), "the page fetches something: {fetch}");
    }
    assert!(!page.contains("id=\"incomplete\""));

    // With a comparison: the run against itself.
    let (_, page) = report(&run, &["--compare", run.to_str().unwrap()]);
    assert!(page.contains("<h2>Comparison</h2>") && page.contains("minus"), "comparison table");

    // Unfinished: no summary, and 3 records left.
    let text = std::fs::read_to_string(run.join("episodes.jsonl")).unwrap();
    let kept: String = text.lines().take(3).map(|l| format!("{l}\n")).collect();
    std::fs::write(run.join("episodes.jsonl"), &kept).unwrap();
    std::fs::remove_file(run.join("summary.json")).unwrap();
    let (_, page) = report(&run, &[]);
    assert!(page.contains("id=\"incomplete\""), "the page says the run is incomplete");
    assert!(page.contains(&format!("3 episodes of {n} planned finished")), "{}", &page[page.find("incomplete\">").unwrap()..][..200]);
    assert_eq!(page.matches("<figure class=\"ep\"").count(), 3);

    // A record whose trace names a node its step does not have: an error naming the record,
    // not a plot with part of the graph.
    let mut first: serde_json::Value = serde_json::from_str(kept.lines().next().unwrap()).unwrap();
    let key = format!("{}/{}/{}", first["dataset"].as_str().unwrap(), first["split"].as_str().unwrap(), first["episode_id"].as_str().unwrap());
    first["agent"]["steps"].as_array_mut().unwrap().last_mut().unwrap()["edges"] = serde_json::json!([[0, 999, 1.0]]);
    let rest: String = kept.lines().skip(1).map(|l| format!("{l}\n")).collect();
    std::fs::write(run.join("episodes.jsonl"), format!("{first}\n{rest}")).unwrap();
    let (code, _, err) = vln(&["report", run.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("episodes.jsonl") && err.contains(&key) && err.contains("edge [0, 999]") && !err.contains("panicked"), "{err}");

    // Not a run folder: an error naming the file, not a panic.
    let empty = t.path().join("not_a_run");
    std::fs::create_dir(&empty).unwrap();
    let (code, _, err) = vln(&["report", empty.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("run.json") && !err.contains("panicked"), "{err}");
}

fn chromium() -> PathBuf {
    let p = PathBuf::from(std::env::var_os("VLN_CHROMIUM").unwrap_or_else(|| "/usr/bin/chromium".into()));
    assert!(p.is_file(), "{} not found: the browser test needs Debian's chromium (`apt-get install chromium`; .ci/run installs it), or VLN_CHROMIUM", p.display());
    p
}

/// Headless chromium on a page: its stderr (console messages are logged there) and what the
/// flag makes of it.
fn headless(page: &Path, profile: &Path, flag: &str, url_suffix: &str) -> (String, Vec<u8>) {
    let url = format!("file://{}{url_suffix}", page.display());
    let out = Command::new(chromium())
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(["--enable-logging=stderr", "--v=0", "--window-size=1400,2400", "--virtual-time-budget=5000"])
        .arg(flag)
        .arg(url)
        .output()
        .expect("run chromium");
    assert!(out.status.success(), "chromium failed: {}", String::from_utf8_lossy(&out.stderr));
    (String::from_utf8_lossy(&out.stderr).into_owned(), out.stdout)
}

#[test]
fn the_page_in_a_headless_browser() {
    let t = tempfile::tempdir().unwrap();
    let (run, recs) = graph_run(t.path());
    let (page, _) = report(&run, &[]);
    let shot = t.path().join("report.png");
    let (log, _) = headless(&page, &t.path().join("profile1"), &format!("--screenshot={}", shot.display()), "");
    let console: Vec<&str> = log.lines().filter(|l| l.contains("CONSOLE") || l.contains("Uncaught")).collect();
    assert!(console.is_empty(), "console messages: {console:?}");
    // the screenshot: a real PNG whose pixels are not one colour (the plots are drawn)
    let png = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).expect("screenshot written")));
    let mut reader = png.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(info.width >= 1000 && info.height >= 1000);
    let colours: std::collections::BTreeSet<&[u8]> = buf.chunks(info.color_type.samples()).collect();
    assert!(colours.len() > 50, "{} colours: the page looks empty", colours.len());
    if let Some(keep) = std::env::var_os("VLN_REPORT_SCREENSHOT") {
        std::fs::copy(&shot, keep).unwrap();
    }

    // the script ran (the table is bound) and a #sort link sorts by NE, descending
    let (log, dom) = headless(&page, &t.path().join("profile2"), "--dump-dom", "#sort=NE:desc");
    assert!(!log.contains("Uncaught"), "{log}");
    let dom = String::from_utf8(dom).unwrap();
    assert!(dom.contains("data-sortable=\"ready\""), "the sort script did not run");
    let table = &dom[dom.find("id=\"episodes\"").unwrap()..];
    let table = &table[..table.find("</table>").unwrap()];
    let ne: Vec<f64> = table.split("<tr>").skip(2).map(|row| row.split("data-v=\"").nth(6).unwrap().split('"').next().unwrap().parse::<f64>().unwrap()).collect();
    assert_eq!(ne.len(), recs.len());
    assert!(ne.windows(2).all(|w| w[0] >= w[1]), "not sorted by NE descending: {ne:?}");
    let mut want: Vec<f64> = recs.iter().map(|r| r.metrics.as_ref().unwrap().ne).collect();
    want.sort_by(|a, b| b.total_cmp(a));
    assert_eq!(ne, want);
}
