use super::{ExitStatus, UsageError};
use crate::cli::{TableArgs, TableFormat};
use anyhow::Context;
use vln::report::paper::{self, Provenance};
use vln::report::Table;
use vln::run::ablate::{self, ABLATION_FILE};
use vln::results::io::load_summary;

/// `vln table`: a paper table alone, or a run or an ablation beside it.
pub fn table(args: TableArgs) -> anyhow::Result<ExitStatus> {
    let papers = paper::load_dir(&args.references)?;
    if args.list {
        for p in &papers {
            outln!("{} ({}, agent `{}`)", p.paper.name, p.paper.id, p.paper.pipeline);
            for t in &p.tables {
                outln!("  Table {:<4} {:<10} {:>2} rows  {}", t.number, format!("{:?}", t.kind).to_lowercase(), t.rows.len(), t.caption);
            }
        }
        return Ok(ExitStatus::Success);
    }
    let out = match &args.run {
        None => {
            let name = args.paper.as_deref().ok_or_else(|| UsageError("give --run DIR, or --paper NAME to print a paper's table, or --list".into()))?;
            let p = paper::find_paper(&papers, name)?;
            let t = paper::find_table(p, args.table.as_deref().ok_or_else(|| UsageError("--paper without --run needs --table".into()))?)?;
            paper::reported_table(&p.paper, t)
        }
        Some(dir) if dir.join(ABLATION_FILE).exists() || dir.file_name().is_some_and(|n| n == ABLATION_FILE) => {
            let a = ablate::load_ablation(dir)?;
            let name = args.paper.clone().or(a.paper.clone()).ok_or_else(|| UsageError("the ablation names no paper; give --paper".into()))?;
            let p = paper::find_paper(&papers, &name)?;
            let t = match args.table.as_deref().or(a.table.as_deref()) {
                Some(n) => paper::find_table(p, n)?,
                None => return Err(UsageError("the ablation names no paper table; give --table".into()).into()),
            };
            ablate::beside_paper(&a, &p.paper, t)
        }
        Some(dir) => {
            let summary = load_summary(dir)?;
            // The run's config gives the agent options (and so the model directory).
            let cfg_path = if dir.is_dir() { dir.join("config.toml") } else { dir.with_file_name("config.toml") };
            let options = std::fs::read_to_string(&cfg_path)
                .ok()
                .and_then(|t| toml::from_str::<toml::Table>(&t).ok())
                .and_then(|t| t.get("agent").and_then(|a| a.as_table()).cloned())
                .map(|mut a| {
                    a.remove("name");
                    a
                });
            let p = match &args.paper {
                Some(n) => paper::find_paper(&papers, n)?,
                None => paper::paper_for_agent(&papers, &summary.agent).ok_or_else(|| UsageError(format!("agent `{}` implements none of the papers; give --paper", summary.agent)))?,
            };
            let t = match &args.table {
                Some(n) => paper::find_table(p, n)?,
                None => paper::comparison_table_for(p, &summary).with_context(|| format!("{} has no comparison table with numbers; give --table", p.paper.name))?,
            };
            let provenance = Provenance::new(&summary, options.as_ref());
            paper::beside_run(&p.paper, t, &summary, &provenance, args.against.as_deref())?
        }
    };
    emit(&out, args.format, args.out.as_deref())?;
    Ok(ExitStatus::Success)
}

fn emit(t: &Table, format: TableFormat, out: Option<&std::path::Path>) -> anyhow::Result<()> {
    let text = match format {
        TableFormat::Md => t.markdown(),
        TableFormat::Tex => t.latex(),
        TableFormat::Both => format!("{}\n{}", t.markdown(), t.latex()),
    };
    match out {
        Some(path) => vln::results::io::write_atomic(path, text.as_bytes())?,
        None => out!("{text}"),
    }
    Ok(())
}
