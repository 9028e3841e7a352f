//! Configuration errors and validation, for every configuration file locd reads (the daemon's config, an estimator
//! file): errors that name the file, line, column and key, and one way for a section to check its values.
//!
//! Two kinds of mistakes are reported, both as `FILE:LINE:COLUMN: KEY: what is wrong`:
//! - what serde finds while deserializing: syntax errors, unknown keys (every section denies them), wrong types;
//! - what [`Validate`] finds afterwards: values of the right type but out of range or inconsistent.
//!
//! A section only has to implement [`Validate`] to take part; this module knows no section.

use serde::de::DeserializeOwned;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// A configuration problem, located in its file.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigError {
    pub file: PathBuf,
    /// 1-based; absent when the problem is not in the text (the file could not be read).
    pub line: Option<usize>,
    /// 1-based, in characters.
    pub column: Option<usize>,
    /// Dotted key path, for example `server.mode`.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.column {
                write!(f, ":{column}")?;
            }
        }
        if let Some(key) = &self.key {
            write!(f, ": {key}")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

impl ConfigError {
    /// `file` could not be read at all.
    pub fn unreadable(file: &Path, e: &std::io::Error) -> ConfigError {
        ConfigError {
            file: file.to_path_buf(),
            line: None,
            column: None,
            key: None,
            message: format!("cannot read: {e}"),
        }
    }
}

/// Range and consistency checks a config section runs after deserializing.
pub trait Validate {
    /// Reports every problem through `check` (keys relative to this section).
    fn validate(&self, check: &mut Checker);
}

/// Collects validation problems with their dotted key paths.
#[derive(Debug, Default)]
pub struct Checker {
    prefix: Vec<String>,
    problems: Vec<(String, String)>,
}

impl Checker {
    /// Runs `f` with keys prefixed by `name` (a section or sub-table).
    pub fn section(&mut self, name: &str, f: impl FnOnce(&mut Checker)) {
        self.prefix.push(name.to_string());
        f(self);
        self.prefix.pop();
    }

    /// Validates a nested section.
    pub fn nested(&mut self, name: &str, section: &dyn Validate) {
        self.section(name, |c| section.validate(c));
    }

    /// Reports `message` against `key` unless `ok`.
    pub fn require(&mut self, key: &str, ok: bool, message: impl FnOnce() -> String) {
        if !ok {
            let path = self
                .prefix
                .iter()
                .map(String::as_str)
                .chain([key])
                .collect::<Vec<_>>()
                .join(".");
            self.problems.push((path, message()));
        }
    }

    /// A section whose cargo feature this build lacks (`built` is `cfg!(feature = ...)`; the section and its
    /// feature share `name`): reported against `key`, so that a config stays valid across builds yet is never
    /// silently ignored by one that cannot serve it. `what` names what the feature adds.
    pub fn require_feature(&mut self, key: &str, built: bool, name: &str, what: &str) {
        self.require(key, built, || {
            format!("this locd was built without {what} (cargo feature `{name}`); remove [{name}] or rebuild with --features {name}")
        });
    }

    /// `value` must lie in `range` (inclusive); `unit` is shown in the message.
    pub fn range<T: PartialOrd + fmt::Display + Copy>(&mut self, key: &str, value: T, min: T, max: T, unit: &str) {
        // Written so that NaN fails too.
        let inside = value >= min && value <= max;
        self.require(key, inside, || {
            format!("{value} is out of range: must be {min} to {max} {unit}")
        });
    }

    /// `value` must be finite and strictly positive.
    pub fn positive(&mut self, key: &str, value: f64, unit: &str) {
        self.require(key, value.is_finite() && value > 0.0, || {
            format!("{value} is out of range: must be a positive number of {unit}")
        });
    }

    pub fn problems(&self) -> &[(String, String)] {
        &self.problems
    }

    /// The first problem as an error located in `text`, the document the checked values came from.
    pub fn first_problem(&self, text: &str, file: &Path) -> Result<(), ConfigError> {
        match self.problems.first() {
            Some((key, message)) => Err(error_at(text, file, key, message.clone())),
            None => Ok(()),
        }
    }
}

/// Deserializes and validates a whole TOML document, reporting the first problem against `file`.
pub fn parse_toml<T: DeserializeOwned + Validate>(text: &str, file: &Path) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|e| serde_error(text, file, &e))?;
    let mut check = Checker::default();
    value.validate(&mut check);
    check.first_problem(text, file)?;
    Ok(value)
}

/// A problem with the dotted `key` of the TOML document `text`, located where the key is written. A key segment
/// `name[i]` is entry `i` (from 0) of the array `name`, such as an array of tables.
pub fn error_at(text: &str, file: &Path, key: &str, message: String) -> ConfigError {
    let span = locate_key(text, key);
    let (line, column) = span.map(|s| line_column(text, s.start)).unzip();
    ConfigError {
        file: file.to_path_buf(),
        line,
        column,
        key: Some(key.to_string()),
        message,
    }
}

/// Reads `path` and [`parse_toml`]s it.
pub fn load_toml<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    parse_toml(&load_toml_text(path)?, path)
}

/// The text of the configuration file `path`.
pub fn load_toml_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError::unreadable(path, &e))
}

fn serde_error(text: &str, file: &Path, e: &toml::de::Error) -> ConfigError {
    let span = e.span();
    let (line, column) = span.clone().map(|s| line_column(text, s.start)).unzip();
    // The key path toml knows is only printed when the error has no source text attached.
    let mut bare = e.clone();
    bare.set_input(None);
    let rendered = bare.to_string();
    let mut key = rendered
        .lines()
        .find_map(|l| l.strip_prefix("in `").and_then(|k| k.strip_suffix('`')))
        .map(str::to_string);
    let message = e.message().trim().to_string();
    // For an unknown key the path is its table; name the key itself.
    if let Some(unknown) = message
        .strip_prefix("unknown field `")
        .and_then(|m| m.split('`').next())
    {
        key = Some(match key {
            Some(table) if !table.is_empty() => format!("{table}.{unknown}"),
            _ => unknown.to_string(),
        });
    }
    if key.is_none() {
        key = span.clone().and_then(|s| key_at(text, s));
    }
    // A document with a duplicate key does not parse, so `key_at` finds nothing; the span is the second key.
    if key.is_none() && message == "duplicate key" {
        key = span.and_then(|s| duplicate_key_at(text, s));
    }
    ConfigError {
        file: file.to_path_buf(),
        line,
        column,
        key,
        message,
    }
}

/// 1-based line and column (in characters) of byte `offset`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].chars().count() + 1)
}

/// The dotted key whose entry covers `span`, from the parsed document.
fn key_at(text: &str, span: Range<usize>) -> Option<String> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut path = vec![];
    let mut table = root.get_ref();
    'descend: loop {
        for (k, v) in table.iter() {
            let covers = |r: Range<usize>| r.start <= span.start && span.end <= r.end;
            if covers(k.span()) || covers(v.span()) {
                path.push(k.get_ref().to_string());
                if let toml::de::DeValue::Table(t) = v.get_ref() {
                    if !covers(k.span()) {
                        table = t;
                        continue 'descend;
                    }
                }
                break 'descend;
            }
        }
        break;
    }
    (!path.is_empty()).then(|| path.join("."))
}

/// The dotted path of the key written at `span`: the table header above it, then the key as written.
fn duplicate_key_at(text: &str, span: Range<usize>) -> Option<String> {
    let written = text.get(span.clone())?.trim().trim_matches(['[', ']']).trim();
    if written.is_empty() {
        return None;
    }
    let line_start = text.get(..span.start)?.rfind('\n').map_or(0, |i| i + 1);
    // A duplicate table: its header is the whole key.
    if text[line_start..].trim_start().starts_with('[') {
        return Some(written.to_string());
    }
    // Otherwise the key is in the table whose `[table]` or `[[array]]` header comes last before it.
    let table = text[..line_start].lines().rev().find_map(|line| {
        let header = line.trim().strip_prefix('[')?;
        Some(header.trim_start_matches('[').split(']').next()?.trim().to_string())
    });
    Some(match table {
        Some(table) if !table.is_empty() => format!("{table}.{written}"),
        _ => written.to_string(),
    })
}

/// Where the dotted `key` is written in `text` (its last segment, or the nearest table that exists).
fn locate_key(text: &str, key: &str) -> Option<Range<usize>> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut table = root.get_ref();
    let mut found = None;
    for segment in key.split('.') {
        let (name, index) = match segment.strip_suffix(']').and_then(|s| s.split_once('[')) {
            Some((name, i)) => (name, i.parse::<usize>().ok()),
            None => (segment, None),
        };
        let Some((k, v)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == name) else {
            break;
        };
        found = Some(k.span());
        let mut value = v;
        if let (Some(i), toml::de::DeValue::Array(items)) = (index, v.get_ref()) {
            match items.get(i) {
                Some(item) => {
                    found = Some(item.span());
                    value = item;
                }
                None => break,
            }
        }
        match value.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => break,
        }
    }
    found
}
