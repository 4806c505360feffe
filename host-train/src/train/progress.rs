//! `metrics.csv` and the progress display.
//!
//! `metrics.csv` columns: `step,loss,ema_test_loss,lr,steps_per_s,wall_s`. `loss` is the
//! training batch loss of that step; `ema_test_loss` the EMA model's loss on the fixed
//! held-out batch with fixed noise (empty when not evaluated at that step); `lr` the step's
//! learning rate; `steps_per_s` the rate since the previous row; `wall_s` seconds of training
//! in this run folder, summed over resumed pieces. Numbers are written in Rust's shortest
//! round-trip form. A row is appended and flushed every `log_every` steps and at evaluation
//! steps; on resume, rows after the checkpoint's step are dropped first.

use std::fs::{File, OpenOptions};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};

use super::TrainError;

/// The header line.
pub const HEADER: &str = "step,loss,ema_test_loss,lr,steps_per_s,wall_s";

/// An open metrics.csv.
pub struct Metrics {
    file: File,
    path: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

impl Metrics {
    /// Opens `path` for appending. With `keep_up_to = Some(step)` existing rows after `step`
    /// are removed first (atomically); with `None` the file starts afresh.
    pub fn open(path: &Path, keep_up_to: Option<u64>) -> Result<Metrics, TrainError> {
        let mut text = format!("{HEADER}\n");
        if let (Some(keep), Ok(old)) = (keep_up_to, std::fs::read_to_string(path)) {
            for line in old.lines().skip(1) {
                let step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
                if matches!(step, Some(s) if s <= keep) {
                    text.push_str(line);
                    text.push('\n');
                }
            }
        }
        crate::atomic::write_atomic(path, text.as_bytes()).map_err(io(path))?;
        let file = OpenOptions::new().append(true).open(path).map_err(io(path))?;
        Ok(Metrics {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Appends one row and flushes it.
    pub fn row(
        &mut self,
        step: u64,
        loss: f64,
        ema_test_loss: Option<f64>,
        lr: f64,
        steps_per_s: f64,
        wall_s: f64,
    ) -> Result<(), TrainError> {
        let eval = ema_test_loss.map(|v| v.to_string()).unwrap_or_default();
        let line = format!("{step},{loss},{eval},{lr},{steps_per_s:.4},{wall_s:.3}\n");
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(io(&self.path))
    }
}

/// A progress bar on a terminal, plain lines on stderr otherwise (or nothing when quiet).
pub enum Progress {
    /// indicatif bar.
    Bar(ProgressBar),
    /// Lines to stderr.
    Plain,
    /// Silent.
    Quiet,
}

impl Progress {
    /// For `total` steps starting at `start`.
    pub fn new(start: u64, total: u64, quiet: bool) -> Progress {
        if quiet {
            return Progress::Quiet;
        }
        if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template(
                    "{bar:30.cyan/blue} {pos}/{len} {msg} [{elapsed_precise} < {eta_precise}]",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            bar.set_position(start);
            Progress::Bar(bar)
        } else {
            Progress::Plain
        }
    }

    /// Reports step `step` of `total`.
    pub fn update(
        &self,
        step: u64,
        total: u64,
        loss: f64,
        ema_test_loss: Option<f64>,
        steps_per_s: f64,
        log_line: bool,
    ) {
        let eval = ema_test_loss
            .map(|v| format!(" ema_test_loss {v:.4}"))
            .unwrap_or_default();
        match self {
            Progress::Bar(bar) => {
                bar.set_position(step);
                if log_line || ema_test_loss.is_some() {
                    bar.set_message(format!("loss {loss:.4}{eval} {steps_per_s:.2} steps/s"));
                }
            }
            Progress::Plain if log_line => {
                let eta = if steps_per_s > 0.0 {
                    (total - step) as f64 / steps_per_s
                } else {
                    f64::NAN
                };
                eprintln!("step {step}/{total} loss {loss:.5}{eval} {steps_per_s:.2} steps/s eta {eta:.0} s");
            }
            _ => {}
        }
    }

    /// Prints a message without breaking the bar.
    pub fn println(&self, msg: &str) {
        match self {
            Progress::Bar(bar) => bar.println(msg),
            Progress::Plain => eprintln!("{msg}"),
            Progress::Quiet => {}
        }
    }

    /// Ends the bar.
    pub fn finish(&self) {
        if let Progress::Bar(bar) = self {
            bar.abandon();
            eprintln!();
        }
    }
}
