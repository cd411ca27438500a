use super::{ExitStatus, UsageError};
use crate::cli::{CacheCommand, CacheInfoArgs, CachePruneArgs};
use vln::models::store::{prune, scan, NamespaceSummary};
use vln::report::Table;

pub fn cache(cmd: CacheCommand) -> anyhow::Result<ExitStatus> {
    match cmd {
        CacheCommand::Info(args) => info(args),
        CacheCommand::Prune(args) => prune_command(args),
    }
}

fn age(s: Option<f64>) -> String {
    match s {
        None => "-".into(),
        Some(s) if s < 3600.0 => format!("{:.0} min", s / 60.0),
        Some(s) if s < 86400.0 => format!("{:.1} h", s / 3600.0),
        Some(s) => format!("{:.1} d", s / 86400.0),
    }
}

fn info(args: CacheInfoArgs) -> anyhow::Result<ExitStatus> {
    let all = scan(&args.store)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&all)?);
        return Ok(ExitStatus::Success);
    }
    let mut t = Table::new(
        format!("feature store {}", args.store.display()),
        ["namespace", "scene", "encoder", "input", "entries", "nodes", "bytes", "bytes per node", "newest"],
    );
    for ns in &all {
        let (scene, encoder, input) = match &ns.info {
            Some(i) => (i.scene.clone(), format!("{} ({})", i.encoder, &i.encoder_sha256[..i.encoder_sha256.len().min(12)]), i.input.clone()),
            None => ("?".into(), "? (no namespace.json)".into(), "?".into()),
        };
        let per_node = ns.bytes.checked_div(ns.nodes).unwrap_or(0);
        t.push([ns.id[..12.min(ns.id.len())].to_string(), scene, encoder, input, ns.entries.to_string(), ns.nodes.to_string(), ns.bytes.to_string(), per_node.to_string(), age(ns.newest_age_s)]);
    }
    let (entries, bytes): (u64, u64) = all.iter().fold((0, 0), |(e, b), n| (e + n.entries, b + n.bytes));
    t.note(format!("{} namespaces, {entries} entries, {bytes} bytes of entries (on disk each entry takes at least one filesystem block)", all.len()));
    outln!("{}", t.markdown());
    Ok(ExitStatus::Success)
}

fn prune_command(args: CachePruneArgs) -> anyhow::Result<ExitStatus> {
    if args.older_than.is_some_and(|d| !(d.is_finite() && d >= 0.0)) {
        return Err(UsageError("--older-than must be a number of days >= 0".into()).into());
    }
    let all = scan(&args.store)?;
    // every --namespace must name exactly one namespace: a typo must not prune nothing silently
    let mut chosen: Vec<String> = Vec::new();
    for prefix in &args.namespace {
        let hits: Vec<&NamespaceSummary> = all.iter().filter(|n| n.id.starts_with(prefix.as_str())).collect();
        match hits.len() {
            1 => chosen.push(hits[0].id.clone()),
            0 => return Err(UsageError(format!("--namespace {prefix}: no such namespace in {} (see `vln cache info`)", args.store.display())).into()),
            n => return Err(UsageError(format!("--namespace {prefix}: {n} namespaces start with it; give more of the id")).into()),
        }
    }
    let limit = args.older_than.map(|d| d * 86400.0);
    let p = prune(
        &args.store,
        |n| args.all || chosen.contains(&n.id) || limit.is_some_and(|l| n.newest_age_s.is_none_or(|a| a > l)),
        args.verify,
    )?;
    outln!(
        "removed {} namespaces ({} entries), {} corrupt entries, {} temporaries; {} bytes freed",
        p.namespaces,
        p.entries,
        p.corrupt,
        p.temporaries,
        p.bytes
    );
    Ok(ExitStatus::Success)
}
