//! `traj`: the command-line tool. See `traj --help`.

use std::io::Write;

use clap::Parser;
use traj_host::cli::{self, Cli};

fn main() {
    let args = Cli::parse();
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
