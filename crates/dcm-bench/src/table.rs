//! A small named-column table: what every suite writes as CSV into the results folder and
//! what the report reads back (so a report can combine runs made at different times, e.g. a
//! soak run separately).

use std::path::Path;

use anyhow::{Context, Result};

use crate::stats::Summary;

/// Rows of named columns (all values kept as text).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows, `header.len()` values each.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table with these columns.
    pub fn new(header: &[&str]) -> Table {
        Table {
            header: header.iter().map(|s| (*s).to_string()).collect(),
            rows: vec![],
        }
    }

    /// Appends a row (must match the header's length).
    pub fn push(&mut self, row: Vec<String>) {
        debug_assert_eq!(row.len(), self.header.len());
        self.rows.push(row);
    }

    /// Column index.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// Value of `name` in row `r` as a number (NaN when missing or not a number).
    pub fn num(&self, r: usize, name: &str) -> f64 {
        self.col(name)
            .and_then(|c| self.rows.get(r).and_then(|row| row.get(c)))
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    }

    /// Value of `name` in row `r` as text.
    pub fn text(&self, r: usize, name: &str) -> String {
        self.col(name)
            .and_then(|c| self.rows.get(r).and_then(|row| row.get(c)))
            .cloned()
            .unwrap_or_default()
    }

    /// Writes CSV (values must not contain commas; text columns use `;` instead).
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let mut s = self.header.join(",");
        s.push('\n');
        for r in &self.rows {
            s.push_str(&r.join(","));
            s.push('\n');
        }
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
    }

    /// Reads CSV written by [`Table::write_csv`].
    pub fn read_csv(path: &Path) -> Result<Table> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        Ok(Table { header, rows })
    }
}

/// Column names `<prefix>_p50`, `_p99`, `_p999`, `_max`, `_n` of a summary.
pub fn summary_cols(prefix: &str) -> Vec<String> {
    ["p50", "p99", "p999", "max", "n"]
        .iter()
        .map(|s| format!("{prefix}_{s}"))
        .collect()
}

/// The values of [`summary_cols`] (`digits` after the point).
pub fn summary_vals(s: &Summary, digits: usize) -> Vec<String> {
    vec![
        format!("{:.*}", digits, s.p50),
        format!("{:.*}", digits, s.p99),
        format!("{:.*}", digits, s.p999),
        format!("{:.*}", digits, s.max),
        s.n.to_string(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip() {
        let mut t = Table::new(&["a", "b"]);
        t.push(vec!["1.5".into(), "x;y".into()]);
        let dir = std::env::temp_dir().join(format!("dcm-bench-table-{}", std::process::id()));
        let p = dir.join("t.csv");
        t.write_csv(&p).unwrap();
        let u = Table::read_csv(&p).unwrap();
        assert_eq!(t, u);
        assert_eq!(u.num(0, "a"), 1.5);
        assert!(u.num(0, "b").is_nan());
        assert_eq!(u.text(0, "b"), "x;y");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
