//! The error type of this crate: every loader error names the file and, where it applies, the
//! 1-based line and the field.

use std::path::{Path, PathBuf};

/// Everything that can go wrong while loading a dataset folder, an occupancy map or while
/// building a ground-truth field.
///
/// Parse errors display as `<path>:<line>: field `<name>`: <reason>`, for example
/// ``/data/router_45.txt:12: field `rssi`: not a number: "abc"``.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// Reading a file (or listing a folder) failed for a reason other than its absence.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file or folder being read.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },

    /// A required file does not exist.
    #[error("{}: required file not found", file.display())]
    Missing {
        /// The missing file.
        file: PathBuf,
    },

    /// A field could not be parsed.
    #[error("{}:{line}: field `{field}`: {reason}", file.display())]
    Parse {
        /// The file being parsed.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Name of the field (column header or key).
        field: &'static str,
        /// What is wrong, including the offending text.
        reason: String,
    },

    /// A numeric field is NaN or infinite.
    #[error("{}:{line}: field `{field}`: value is not finite: {value:?}", file.display())]
    NonFinite {
        /// The file being parsed.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Name of the field.
        field: &'static str,
        /// The offending text.
        value: String,
    },

    /// A row has the wrong number of columns.
    #[error("{}:{line}: expected {expected} columns, found {found}", file.display())]
    ColumnCount {
        /// The file being parsed.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Number of columns the format requires.
        expected: usize,
        /// Number of columns found.
        found: usize,
    },

    /// The header line of a CSV file is not the expected one.
    #[error("{}:1: bad header: expected {expected:?}, found {found:?}", file.display())]
    Header {
        /// The file being parsed.
        file: PathBuf,
        /// The required header.
        expected: String,
        /// The header found.
        found: String,
    },

    /// `router_info.csv` lists the same grid point twice.
    #[error(
        "{}:{line}: duplicate transmitter Col {col} Row {row} (first listed on line {first_line})",
        file.display()
    )]
    DuplicateRow {
        /// The `router_info.csv` file.
        file: PathBuf,
        /// 1-based line of the second occurrence.
        line: usize,
        /// 1-based line of the first occurrence.
        first_line: usize,
        /// Grid column.
        col: u32,
        /// Grid row.
        row: u32,
    },

    /// Two grid points of `router_info.csv` map to the same `router_{Col}{Row}.txt` file name
    /// (e.g. Col 1 Row 10 and Col 11 Row 0 both give `router_110.txt`).
    #[error(
        "{}: file name is ambiguous: it names both Col {} Row {} and Col {} Row {}",
        file.display(), first.0, first.1, second.0, second.1
    )]
    AmbiguousName {
        /// The ambiguous file name (in the dataset folder).
        file: PathBuf,
        /// The first (Col, Row) producing this name.
        first: (u32, u32),
        /// The second (Col, Row) producing this name.
        second: (u32, u32),
    },

    /// A `router_*.txt` file in the folder whose name matches no grid point of
    /// `router_info.csv` (the info file and the data files disagree).
    #[error("{}: no row of router_info.csv names this transmitter file", file.display())]
    UnmatchedFile {
        /// The orphan file.
        file: PathBuf,
    },

    /// The dataset holds nothing usable.
    #[error("{}: empty dataset: {reason}", dir.display())]
    EmptyDataset {
        /// The dataset folder (or file).
        dir: PathBuf,
        /// What is missing.
        reason: String,
    },

    /// The PGM header is malformed or unsupported.
    #[error("{}: PGM header: {reason}", file.display())]
    PgmHeader {
        /// The image file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// The PGM file ends before all pixels were read.
    #[error(
        "{}: PGM data truncated: expected {expected} pixel bytes, found {found}",
        file.display()
    )]
    PgmTruncated {
        /// The image file.
        file: PathBuf,
        /// width * height.
        expected: usize,
        /// Bytes present after the header.
        found: usize,
    },

    /// A key of the map YAML is unknown, duplicated or has a bad value.
    #[error("{}:{line}: key `{key}`: {reason}", file.display())]
    YamlKey {
        /// The YAML file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The key.
        key: String,
        /// What is wrong.
        reason: String,
    },

    /// A required key of the map YAML is absent.
    #[error("{}: missing key `{key}`", file.display())]
    YamlMissingKey {
        /// The YAML file.
        file: PathBuf,
        /// The absent key.
        key: &'static str,
    },

    /// A line of the map YAML is not `key: value` or a list item.
    #[error("{}:{line}: YAML syntax: {reason}", file.display())]
    YamlSyntax {
        /// The YAML file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },

    /// The folder does not hold exactly one `*.yaml` map description.
    #[error("{}: expected exactly one *.yaml map file, found {found}", dir.display())]
    MapFileCount {
        /// The folder searched.
        dir: PathBuf,
        /// How many were found.
        found: usize,
    },

    /// A configuration value (bandwidth, k, raster step...) is out of range.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The offending parameter.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl WorldError {
    /// Wraps an I/O error, turning "not found" into [`WorldError::Missing`].
    pub(crate) fn io(file: &Path, source: std::io::Error) -> Self {
        if source.kind() == std::io::ErrorKind::NotFound {
            WorldError::Missing {
                file: file.to_path_buf(),
            }
        } else {
            WorldError::Io {
                file: file.to_path_buf(),
                source,
            }
        }
    }
}
