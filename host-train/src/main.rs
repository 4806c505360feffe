//! `traj`: the command-line tool. See `traj --help`.

use std::io::Write;

use clap::Parser;
use traj_host::cli::{self, Cli};

fn main() {
    let args = match Cli::try_parse() {
        Ok(args) => args,
        Err(e) if !e.use_stderr() => e.exit(), // --help and --version
        Err(e) => {
            // One line, as for every other error: clap's first line names the problem; the
            // usage block it would print after it is what `--help` shows.
            let text = e.to_string();
            let problem: Vec<&str> = text
                .lines()
                .map(str::trim)
                .skip_while(|l| l.is_empty())
                .take_while(|l| !l.is_empty() && !l.starts_with("Usage:"))
                .collect();
            let problem = problem.join(" ");
            let problem = problem.strip_prefix("error: ").unwrap_or(&problem);
            eprintln!("error: {problem} (see --help)");
            std::process::exit(2);
        }
    };
    traj_host::interrupt::install();
    match cli::run(&args) {
        Ok(report) => {
            let text = if args.json {
                report.json.to_string()
            } else {
                report.text
            };
            // A closed pipe (`traj ... | head`) is the reader's choice, not an error.
            let mut out = std::io::stdout().lock();
            if let Err(e) = writeln!(out, "{text}").and_then(|()| out.flush())
                && e.kind() != std::io::ErrorKind::BrokenPipe
            {
                eprintln!("error: writing the report: {e}");
                std::process::exit(2);
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    }
}
