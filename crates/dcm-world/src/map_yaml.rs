//! The ROS `map_server` map description (`*.yaml`), parsed by a small hand-written reader.
//!
//! Supported syntax: top-level `key: value` lines, `#` comments, quoted or bare scalars, and
//! the origin either as a flow list `[x, y, yaw]` or as a block list of `- v` lines.

use std::path::{Path, PathBuf};

use dcm_core::Vec2;

use crate::error::WorldError;
use crate::fields::{FieldAt, invalid, parse_f64};

/// The keys a map YAML may hold (`mode` is optional, all others are required).
const KEYS: [&str; 7] = [
    "image",
    "resolution",
    "origin",
    "negate",
    "occupied_thresh",
    "free_thresh",
    "mode",
];

/// Contents of a map YAML file.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMeta {
    /// The image file, resolved against the YAML file's folder.
    pub image: PathBuf,
    /// Metres per pixel.
    pub resolution: f64,
    /// World position of the lower-left corner of the lower-left pixel (the yaw must be 0).
    pub origin: Vec2,
    /// If true, p = value / 255 instead of (255 - value) / 255.
    pub negate: bool,
    /// Cells with occupancy probability above this are occupied.
    pub occupied_thresh: f64,
    /// Cells with occupancy probability below this are free.
    pub free_thresh: f64,
}

enum Value {
    Scalar(String),
    List(Vec<(usize, String)>),
}

struct Entry {
    key: &'static str,
    line: usize,
    value: Value,
}

impl MapMeta {
    /// Reads and validates a map YAML file.
    pub fn load(path: &Path) -> Result<MapMeta, WorldError> {
        let text = std::fs::read_to_string(path).map_err(|e| WorldError::io(path, e))?;
        MapMeta::parse(path, &text)
    }

    /// Parses YAML text (`path` names the source in errors and anchors a relative image).
    pub fn parse(path: &Path, text: &str) -> Result<MapMeta, WorldError> {
        let entries = read_entries(path, text)?;
        let get = |key: &'static str| entries.iter().find(|e| e.key == key);
        let need = |key: &'static str| {
            get(key).ok_or(WorldError::YamlMissingKey {
                file: path.to_path_buf(),
                key,
            })
        };
        let key_error = |e: &Entry, reason: String| WorldError::YamlKey {
            file: path.to_path_buf(),
            line: e.line,
            key: e.key.to_string(),
            reason,
        };
        let scalar = |e: &Entry| match &e.value {
            Value::Scalar(s) => Ok(s.clone()),
            Value::List(_) => Err(key_error(e, "expected a single value, found a list".into())),
        };
        let number = |e: &Entry| -> Result<f64, WorldError> {
            let at = FieldAt {
                file: path,
                line: e.line,
                field: e.key,
            };
            parse_f64(at, &scalar(e)?)
        };

        let image_entry = need("image")?;
        let image_name = scalar(image_entry)?;
        if image_name.is_empty() {
            return Err(key_error(image_entry, "empty image path".into()));
        }
        let image = path
            .parent()
            .unwrap_or(Path::new(""))
            .join(Path::new(&image_name));

        let res_entry = need("resolution")?;
        let resolution = number(res_entry)?;
        if resolution <= 0.0 {
            return Err(key_error(
                res_entry,
                format!("must be > 0, got {resolution}"),
            ));
        }

        let origin_entry = need("origin")?;
        let origin = parse_origin(path, origin_entry)?;

        let negate_entry = need("negate")?;
        let negate = match scalar(negate_entry)?.as_str() {
            "0" | "false" | "False" => false,
            "1" | "true" | "True" => true,
            other => {
                return Err(key_error(
                    negate_entry,
                    format!("expected 0 or 1, got {other:?}"),
                ));
            }
        };

        let thresh = |key: &'static str| -> Result<f64, WorldError> {
            let e = need(key)?;
            let v = number(e)?;
            if (0.0..=1.0).contains(&v) {
                Ok(v)
            } else {
                Err(key_error(e, format!("must lie in [0, 1], got {v}")))
            }
        };
        let occupied_thresh = thresh("occupied_thresh")?;
        let free_thresh = thresh("free_thresh")?;
        if free_thresh > occupied_thresh {
            let e = need("free_thresh")?;
            return Err(key_error(
                e,
                format!("{free_thresh} exceeds occupied_thresh {occupied_thresh}"),
            ));
        }

        if let Some(e) = get("mode") {
            let mode = scalar(e)?;
            if mode != "trinary" && mode != "scale" {
                return Err(key_error(
                    e,
                    format!("mode {mode:?} unsupported (trinary or scale)"),
                ));
            }
        }
        Ok(MapMeta {
            image,
            resolution,
            origin,
            negate,
            occupied_thresh,
            free_thresh,
        })
    }
}

fn parse_origin(path: &Path, e: &Entry) -> Result<Vec2, WorldError> {
    let items: Vec<(usize, String)> = match &e.value {
        Value::List(items) => items.clone(),
        Value::Scalar(s) => {
            let inner = s
                .strip_prefix('[')
                .and_then(|s| s.strip_suffix(']'))
                .ok_or_else(|| WorldError::YamlKey {
                    file: path.to_path_buf(),
                    line: e.line,
                    key: e.key.to_string(),
                    reason: format!("expected a list [x, y, yaw], got {s:?}"),
                })?;
            inner
                .split(',')
                .map(|v| (e.line, unquote(v.trim()).to_string()))
                .collect()
        }
    };
    if items.len() != 3 {
        return Err(WorldError::YamlKey {
            file: path.to_path_buf(),
            line: e.line,
            key: e.key.to_string(),
            reason: format!("expected 3 values [x, y, yaw], got {}", items.len()),
        });
    }
    let mut v = [0.0; 3];
    for (slot, (line, text)) in v.iter_mut().zip(&items) {
        let at = FieldAt {
            file: path,
            line: *line,
            field: "origin",
        };
        *slot = parse_f64(at, text)?;
    }
    if v[2] != 0.0 {
        let at = FieldAt {
            file: path,
            line: items[2].0,
            field: "origin",
        };
        return Err(invalid(
            at,
            format!("rotated maps (yaw {}) are unsupported", v[2]),
        ));
    }
    Ok(Vec2::new(v[0], v[1]))
}

/// Splits the text into top-level entries, rejecting unknown and duplicate keys.
fn read_entries(path: &Path, text: &str) -> Result<Vec<Entry>, WorldError> {
    let syntax = |line: usize, reason: String| WorldError::YamlSyntax {
        file: path.to_path_buf(),
        line,
        reason,
    };
    let mut entries: Vec<Entry> = Vec::new();
    // Whether the last entry had an empty value and may take block-list items.
    let mut open_list = false;
    for (idx, raw) in text.lines().enumerate() {
        let line = idx + 1;
        let content = strip_comment(raw).trim_end();
        let trimmed = content.trim_start();
        if trimmed.is_empty() || trimmed == "---" {
            continue;
        }
        if let Some(item) = trimmed
            .strip_prefix('-')
            .filter(|r| r.is_empty() || r.starts_with(' '))
        {
            let Some(last) = entries.last_mut().filter(|_| open_list) else {
                return Err(syntax(line, "list item without a key".into()));
            };
            let item = unquote(item.trim()).to_string();
            match &mut last.value {
                Value::List(items) => items.push((line, item)),
                Value::Scalar(_) => last.value = Value::List(vec![(line, item)]),
            }
            continue;
        }
        if content.starts_with(char::is_whitespace) {
            return Err(syntax(line, "nested mappings are unsupported".into()));
        }
        let Some((key, value)) = trimmed.split_once(':') else {
            return Err(syntax(
                line,
                format!("expected `key: value`, got {trimmed:?}"),
            ));
        };
        let key = key.trim();
        let value = value.trim();
        let Some(&known) = KEYS.iter().find(|k| **k == key) else {
            return Err(WorldError::YamlKey {
                file: path.to_path_buf(),
                line,
                key: key.to_string(),
                reason: format!("unknown key (expected one of {})", KEYS.join(", ")),
            });
        };
        if let Some(first) = entries.iter().find(|e| e.key == known) {
            return Err(WorldError::YamlKey {
                file: path.to_path_buf(),
                line,
                key: key.to_string(),
                reason: format!("duplicate key (first on line {})", first.line),
            });
        }
        open_list = value.is_empty();
        entries.push(Entry {
            key: known,
            line,
            value: Value::Scalar(unquote(value).to_string()),
        });
    }
    Ok(entries)
}

/// Removes a `#` comment (a `#` at the start or after whitespace, outside quotes).
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev_space = true;
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && prev_space => return &line[..i],
            None => {}
        }
        prev_space = c.is_whitespace();
    }
    line
}

fn unquote(s: &str) -> &str {
    for q in ['"', '\''] {
        if let Some(inner) = s.strip_prefix(q).and_then(|s| s.strip_suffix(q)) {
            return inner;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = "free_thresh: 0.196\nimage: Vis_map.pgm\nnegate: 0\n\
        occupied_thresh: 0.65\norigin:\n- -5.0\n- -1.25\n- 0.0\nresolution: 0.05\n";

    fn parse(text: &str) -> Result<MapMeta, WorldError> {
        MapMeta::parse(Path::new("/d/m.yaml"), text)
    }

    #[test]
    fn parses_block_and_flow_lists() {
        let m = parse(SHIPPED).unwrap();
        assert_eq!(m.image, PathBuf::from("/d/Vis_map.pgm"));
        assert_eq!(m.resolution, 0.05);
        assert_eq!(m.origin, Vec2::new(-5.0, -1.25));
        assert!(!m.negate);
        assert_eq!((m.occupied_thresh, m.free_thresh), (0.65, 0.196));
        let flow = "image: \"a b.pgm\" # comment\nresolution: 0.1\norigin: [1.5, -2, 0]\n\
            negate: 1\noccupied_thresh: 0.6\nfree_thresh: 0.2\nmode: trinary\n";
        let m = parse(flow).unwrap();
        assert_eq!(m.image, PathBuf::from("/d/a b.pgm"));
        assert_eq!(m.origin, Vec2::new(1.5, -2.0));
        assert!(m.negate);
    }

    #[test]
    fn names_missing_and_unknown_keys() {
        let no_res = SHIPPED.replace("resolution: 0.05\n", "");
        let e = parse(&no_res).unwrap_err().to_string();
        assert_eq!(e, "/d/m.yaml: missing key `resolution`");
        let unknown = format!("{SHIPPED}colour: red\n");
        let e = parse(&unknown).unwrap_err().to_string();
        assert!(
            e.starts_with("/d/m.yaml:10: key `colour`: unknown key"),
            "{e}"
        );
        let dup = format!("{SHIPPED}negate: 0\n");
        assert!(
            parse(&dup)
                .unwrap_err()
                .to_string()
                .contains("duplicate key")
        );
    }

    #[test]
    fn rejects_bad_values() {
        let bad_res = SHIPPED.replace("0.05", "fast");
        let e = parse(&bad_res).unwrap_err().to_string();
        assert_eq!(e, "/d/m.yaml:9: field `resolution`: not a number: \"fast\"");
        let nan = SHIPPED.replace("- -1.25", "- .nan");
        assert!(
            parse(&nan)
                .unwrap_err()
                .to_string()
                .contains(":7: field `origin`")
        );
        let rotated = SHIPPED.replace("- 0.0", "- 0.3");
        assert!(parse(&rotated).unwrap_err().to_string().contains("yaw"));
        let short = SHIPPED.replace("- 0.0\n", "");
        assert!(
            parse(&short)
                .unwrap_err()
                .to_string()
                .contains("expected 3 values")
        );
        let swapped = SHIPPED.replace("0.196", "0.7");
        assert!(parse(&swapped).unwrap_err().to_string().contains("exceeds"));
        assert!(parse("image x.pgm\n").is_err());
        assert!(parse("- 1\n").is_err());
    }
}
