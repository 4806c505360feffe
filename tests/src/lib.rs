//! Helpers shared by the integration tests in `tests/tests/`.
//!
//! The pykep oracles are in `tests/data/`, described in `tests/data/README.md`.

pub mod c_example;
pub mod call_graph;
pub mod qemu;

use std::collections::HashMap;
use std::path::PathBuf;

/// Path of an oracle file, `tests/data/<name>`; panics with a clear message when it is
/// missing (the tests cannot run without it).
pub fn oracle_path(name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data").join(name);
    assert!(
        path.exists(),
        "oracle file {} is missing (tests/data/README.md)",
        path.display()
    );
    path
}

/// A CSV table with a header row: columns by name.
pub struct Table {
    columns: HashMap<String, usize>,
    /// The data rows, as text fields.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// Field `name` of `row` as text.
    pub fn text<'a>(&self, row: &'a [String], name: &str) -> &'a str {
        &row[*self.columns.get(name).unwrap_or_else(|| panic!("no column {name}"))]
    }

    /// Field `name` of `row` as f64.
    pub fn num(&self, row: &[String], name: &str) -> f64 {
        let text = self.text(row, name);
        text.parse()
            .unwrap_or_else(|_| panic!("column {name}: not a number: {text}"))
    }
}

/// Reads an oracle CSV (comma-separated, no quoting).
pub fn oracle_csv(name: &str) -> Table {
    let text = std::fs::read_to_string(oracle_path(name)).expect("read oracle csv");
    let mut lines = text.lines();
    let header = lines.next().expect("csv header");
    let columns = header
        .split(',')
        .enumerate()
        .map(|(i, c)| (c.trim().to_string(), i))
        .collect();
    let rows = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|f| f.trim().to_string()).collect())
        .collect();
    Table { columns, rows }
}
