//! The `vln` binary: parse the command line, run the command, map the outcome to an exit code
//! (`vln::exit_codes`). A closed stdout (`vln table --list | head`) ends it quietly.

mod cli;
mod commands;

use clap::Parser;
use std::io::Write;
use vln::exit_codes;

fn main() -> std::process::ExitCode {
    let cli = cli::Cli::parse();
    let code = match commands::run(cli) {
        Ok(status) => status.code(),
        Err(err) if is_broken_pipe(&err) => exit_codes::SUCCESS,
        Err(err) => {
            // stderr closed too: nothing to tell, but still fail.
            let _ = writeln!(std::io::stderr(), "error: {}", error_chain(&err));
            commands::exit_code_of(&err)
        }
    };
    std::process::ExitCode::from(code as u8)
}

/// As ripgrep does: a reader that went away is not an error of ours.
fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe))
}

/// The error and its causes, one per line after the first, leaving out a cause whose text the
/// message before it already contains (library errors often print their source inline).
fn error_chain(err: &anyhow::Error) -> String {
    let mut out = err.to_string();
    for cause in err.chain().skip(1) {
        let text = cause.to_string();
        if !out.contains(&text) {
            out.push_str("\n  caused by: ");
            out.push_str(&text);
        }
    }
    out
}
