//! `traj`: the command-line tool. See `traj --help`.

use clap::Parser;
use traj_host::cli::{self, Cli};

fn main() {
    let args = Cli::parse();
    match cli::run(&args) {
        Ok(report) => {
            if args.json {
                println!("{}", report.json);
            } else {
                println!("{}", report.text);
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    }
}
