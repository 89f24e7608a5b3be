//! Configuration text as users write it: TOML parsed into a configuration
//! type, every refusal one typed [`ConfigError`] whose message is one line
//! naming the file (when there is one), the table and the key, and for a
//! misspelt key or name the nearest known one ("unknown field
//! `max_tilt_deg` in \[thrust\]; did you mean `max_tilt_rad`?").
//!
//! Every front end parses user TOML through [`parse`]: `apm --config FILE`
//! (through [`crate::registry::parse_config`]), the thrust curve and servo
//! configuration of `apm fly` and `apm vehicle`, and Python's `config=`
//! argument when it is TOML text. A configuration that is already a table
//! (Python's `config=` and `vehicle=` dicts) is read with no text in
//! between, by [`from_table`] and [`table_over`]: the same merge, the same
//! refusals and suggestions, without a file or line. The configuration
//! types refuse unknown keys (`#[serde(deny_unknown_fields)]` on each of
//! their tables), so a misspelt key cannot be silently ignored.

use core::fmt;
use serde::de::DeserializeOwned;
use serde::Serialize;

/// What is wrong with a configuration text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Problem {
    /// A key the table does not have.
    UnknownField {
        /// The nearest known keys (by edit distance; several when tied),
        /// empty when none is near.
        suggestions: Vec<String>,
        /// Every key the table takes.
        expected: Vec<String>,
    },
    /// A name (an enum value, e.g. the solver's `kind`) that is none of
    /// the known ones.
    UnknownVariant {
        /// The name given.
        name: String,
        /// The nearest known names, empty when none is near.
        suggestions: Vec<String>,
        /// Every known name.
        expected: Vec<String>,
    },
    /// A key the table needs is missing.
    MissingField,
    /// Anything else (a TOML syntax error, a value of the wrong type): the
    /// parser's message, on one line.
    Other(String),
}

/// Why a configuration text was refused, and where.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// The file the text was read from (named first in the message).
    pub file: Option<String>,
    /// The 1-based line the parser points at, where it tells one.
    pub line: Option<usize>,
    /// The 1-based byte column on [`line`](Self::line): where the parser
    /// points (a value of the wrong type, a syntax error), or the first
    /// character of the key's line when the key was found by name. `None`
    /// when there is no line.
    pub column: Option<usize>,
    /// The keys of the table the error is in, from the top down (an
    /// element of an array of tables with its index: `servos[1]`); empty
    /// for the top level.
    pub table: Vec<String>,
    /// The key at fault (the unknown, missing or ill-typed key), where
    /// there is one; for a value inside an array, the array's key.
    pub key: Option<String>,
    /// Position inside the key's value, e.g. `[0][2]` (arrays only).
    pub index: String,
    /// What is wrong.
    pub problem: Problem,
}

impl ConfigError {
    /// A refusal that is not about one key (e.g. a configuration that
    /// cannot be written back as TOML).
    pub fn other(message: impl Into<String>) -> Self {
        Self {
            file: None,
            line: None,
            column: None,
            table: Vec::new(),
            key: None,
            index: String::new(),
            problem: Problem::Other(message.into()),
        }
    }

    /// The dotted path of the key at fault
    /// (`translational_admittance.params.stiffness`), or of its table when
    /// no key can be told; `None` when the whole text is to blame.
    pub fn field(&self) -> Option<String> {
        let mut parts = self.table.clone();
        parts.extend(self.key.clone());
        (!parts.is_empty()).then(|| parts.join("."))
    }

    /// The first nearest known key or name, if one is near.
    pub fn suggestion(&self) -> Option<&str> {
        match &self.problem {
            Problem::UnknownField { suggestions, .. }
            | Problem::UnknownVariant { suggestions, .. } => {
                suggestions.first().map(String::as_str)
            }
            _ => None,
        }
    }
}

/// `` `a` ``, `` `a` or `b` ``, `` `a`, `b` or `c` ``.
struct Quoted<'a>(&'a [String], &'static str);

impl fmt::Display for Quoted<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.0.len();
        for (i, s) in self.0.iter().enumerate() {
            match i {
                0 => {}
                _ if i + 1 == n => write!(f, " {} ", self.1)?,
                _ => f.write_str(", ")?,
            }
            write!(f, "`{s}`")?;
        }
        Ok(())
    }
}

/// `in [a.b]`, ``in `servos[1]` `` (an element of an array of tables)
/// or `at the top level`, after a space.
struct Table<'a>(&'a [String]);

impl fmt::Display for Table<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            [] => f.write_str(" at the top level"),
            t if t.iter().any(|s| s.contains('[')) => write!(f, " in `{}`", t.join(".")),
            t => write!(f, " in [{}]", t.join(".")),
        }
    }
}

/// `; did you mean ...?`, else `; expected ...`, else `; {none}`.
fn hint(
    f: &mut fmt::Formatter<'_>,
    suggestions: &[String],
    expected: &[String],
    none: &str,
) -> fmt::Result {
    if !suggestions.is_empty() {
        write!(f, "; did you mean {}?", Quoted(suggestions, "or"))
    } else if expected.is_empty() {
        write!(f, "; {none}")
    } else {
        write!(f, "; expected {}", Quoted(expected, "or"))
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.file, self.line, self.column) {
            (Some(file), Some(line), Some(column)) => write!(f, "{file}:{line}:{column}: ")?,
            (Some(file), Some(line), None) => write!(f, "{file}:{line}: ")?,
            (Some(file), None, _) => write!(f, "{file}: ")?,
            (None, _, _) => f.write_str("configuration: ")?,
        }
        let key = self.key.as_deref().unwrap_or("?");
        match &self.problem {
            Problem::UnknownField {
                suggestions,
                expected,
            } => {
                write!(f, "unknown field `{key}`{}", Table(&self.table))?;
                hint(f, suggestions, expected, "the table takes no keys")
            }
            Problem::UnknownVariant {
                name,
                suggestions,
                expected,
            } => {
                write!(f, "unknown value `{name}` of `{key}`{}", Table(&self.table))?;
                hint(f, suggestions, expected, "no value is known")
            }
            Problem::MissingField => write!(f, "missing field `{key}`{}", Table(&self.table)),
            Problem::Other(message) => {
                f.write_str(message)?;
                match self.field() {
                    Some(path) if self.key.is_some() => write!(f, " at `{path}{}`", self.index),
                    Some(_) => write!(f, "{}", Table(&self.table)),
                    None => Ok(()),
                }
            }
        }
    }
}

impl std::error::Error for ConfigError {}

/// The known names nearest to `given`: those at the smallest
/// optimal-string-alignment distance if it is at most a third of the
/// name's length (at least 1: a name of 3 characters or fewer may be one
/// edit off), else those it is a `_`-separated prefix of
/// or that are one of it (`mass` for `mass_kg`). Several when tied, in
/// `known`'s order.
pub fn nearest(given: &str, known: &[String]) -> Vec<String> {
    let limit = given.chars().count().max(3) / 3;
    let best = known
        .iter()
        .map(|k| strsim::osa_distance(given, k))
        .min()
        .unwrap_or(usize::MAX);
    if best <= limit {
        return known
            .iter()
            .filter(|k| strsim::osa_distance(given, k) == best)
            .cloned()
            .collect();
    }
    let lower = given.to_lowercase();
    known
        .iter()
        .filter(|k| {
            let k = k.to_lowercase();
            k == lower
                || k.strip_prefix(lower.as_str())
                    .is_some_and(|rest| rest.starts_with('_'))
                || lower
                    .strip_prefix(k.as_str())
                    .is_some_and(|rest| rest.starts_with('_'))
        })
        .cloned()
        .collect()
}

/// The names serde quotes in "`` `x`, expected one of `a`, `b` ``" after
/// the first (the name given).
fn quoted_after_first(message: &str) -> (Option<String>, Vec<String>) {
    let mut parts = message.split('`').skip(1).step_by(2).map(str::to_string);
    let first = parts.next();
    (first, parts.collect())
}

/// The keys of the table at `path` (`servos[1]` an element of an array
/// of tables) in `reference`, if it has one there.
fn reference_keys(reference: &toml::Value, path: &[String]) -> Vec<String> {
    let mut v = reference;
    for segment in path {
        let (key, index) = split_index(segment);
        let Some(next) = v.as_table().and_then(|t| t.get(&key)) else {
            return Vec::new();
        };
        v = next;
        // Any element of an array of tables has the keys.
        if let toml::Value::Array(items) = v {
            let i = index
                .trim_matches(|c| c == '[' || c == ']')
                .parse::<usize>()
                .unwrap_or(0);
            match items.get(i).or(items.first()) {
                Some(item) => v = item,
                None => return Vec::new(),
            }
        }
    }
    match v {
        toml::Value::Table(t) => t.keys().cloned().collect(),
        _ => Vec::new(),
    }
}

/// The largest index at most `i` (and at most `text.len()`) that is a
/// character boundary of `text`.
fn floor_char_boundary(text: &str, i: usize) -> usize {
    let mut i = i.min(text.len());
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// The 1-based byte column of the first character that is not white
/// space on 1-based `line` of `text` (1 for a blank line).
fn indent_column(text: &str, line: usize) -> Option<usize> {
    let l = text.lines().nth(line.checked_sub(1)?)?;
    Some(l.len() - l.trim_start().len() + 1)
}

/// Whether 1-based `line` of `text` is a table header.
fn is_header(text: &str, line: usize) -> bool {
    text.lines()
        .nth(line - 1)
        .is_some_and(|l| l.trim_start().starts_with('['))
}

/// The 1-based line of `key = ...` in the table whose header is at 1-based
/// `header` (before the next header).
fn key_line(text: &str, header: usize, key: &str) -> Option<usize> {
    text.lines()
        .enumerate()
        .skip(header)
        .map(|(i, l)| (i + 1, l.trim()))
        .take_while(|(_, l)| !l.starts_with('['))
        .find(|(_, l)| {
            l.strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|(i, _)| i)
}

/// The table header in effect at 1-based `line` of `text` and the key on
/// that line, if it has one (for errors the parser gives no path for).
fn line_context(text: &str, line: usize) -> (Vec<String>, Option<String>) {
    let mut table = Vec::new();
    let mut key = None;
    for (i, l) in text.lines().enumerate().take(line) {
        let t = l.trim();
        if t.starts_with('[') {
            let inner = t.trim_start_matches('[');
            let inner = inner.split(']').next().unwrap_or("");
            table = inner
                .split('.')
                .map(|s| s.trim().trim_matches('"').to_string())
                .filter(|s| !s.is_empty())
                .collect();
        }
        if i + 1 == line && !t.starts_with('[') {
            key = t
                .split_once('=')
                .map(|(k, _)| k.trim().trim_matches('"').to_string())
                .filter(|k| !k.is_empty());
        }
    }
    (table, key)
}

/// Parses the TOML `text` into `C`. `file` names the text in the error;
/// `reference` (the configuration the text replaces, as `apm config`
/// prints it) adds the keys it prints to serde's own list of each table's
/// keys when looking for the nearest one (an internally tagged enum's tag,
/// the solver's `kind`, is in the printed table but not in serde's list).
pub fn parse<C: DeserializeOwned + Serialize>(
    text: &str,
    file: Option<&str>,
    reference: &C,
) -> Result<C, Box<ConfigError>> {
    // A syntax error is found before any value is read: no path yet.
    let de = toml::Deserializer::parse(text).map_err(|e| {
        Box::new(describe(&e, text, file, Vec::new(), || {
            toml::Value::try_from(reference).ok()
        }))
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        Box::new(describe(e.inner(), text, file, keys_of(e.path()), || {
            toml::Value::try_from(reference).ok()
        }))
    })
}

/// serde's path to an error as keys from the top down, an array's index
/// on its key (`servos[1]`, `kp[0][2]`).
fn keys_of(at: &serde_path_to_error::Path) -> Vec<String> {
    let mut path: Vec<String> = Vec::new();
    for s in at.iter() {
        match s {
            serde_path_to_error::Segment::Map { key } => path.push(key.clone()),
            serde_path_to_error::Segment::Enum { variant } => path.push(variant.clone()),
            serde_path_to_error::Segment::Seq { index } => match path.last_mut() {
                Some(last) => last.push_str(&format!("[{index}]")),
                None => path.push(format!("[{index}]")),
            },
            serde_path_to_error::Segment::Unknown => path.push("?".into()),
        }
    }
    path
}

/// Reads the configuration `table` into `C` as it is, with no text in
/// between: the typed twin of [`parse`] for a configuration that is
/// already a table (Python's `config=` dict, a `vehicle=` dict). The
/// errors are [`parse`]'s for the same keys (the table and key at fault,
/// the nearest known key, `reference`'s keys among the known ones), with
/// no file, line or column: there is no text to point into.
pub fn from_table<C: DeserializeOwned + Serialize>(
    table: toml::Table,
    reference: &C,
) -> Result<C, Box<ConfigError>> {
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
        Box::new(describe(e.inner(), "", None, keys_of(e.path()), || {
            toml::Value::try_from(reference).ok()
        }))
    })
}

/// `base` as the table `apm config` prints.
fn base_table<C: Serialize>(base: &C) -> Result<toml::Table, Box<ConfigError>> {
    match toml::Value::try_from(base) {
        Ok(toml::Value::Table(t)) => Ok(t),
        _ => Err(Box::new(ConfigError::other(
            "the base configuration is not a TOML table",
        ))),
    }
}

/// `layers` laid over `base` in order ([`merge`]) and read as a whole
/// ([`from_table`]): the core of [`parse_over`] and [`table_over`].
fn merged_over<C: DeserializeOwned + Serialize>(
    base: &C,
    layers: impl IntoIterator<Item = toml::Table>,
) -> Result<C, Box<ConfigError>> {
    let mut merged = base_table(base)?;
    for layer in layers {
        merge(&mut merged, layer);
    }
    from_table(merged, base)
}

/// The partial configuration `table` laid over `base` into `C`, with no
/// text in between: the typed twin of [`parse_over`] for one layer that is
/// already a table (Python's `config=` dict). The same rules: a table
/// that reads alone as a full configuration is that configuration;
/// otherwise its tables merge key by key into `base` ([`merge_tables`]), and the
/// result is read as a whole, so an unknown key (with the nearest known
/// one), a wrong type (with the value given) or a solver kind without its
/// keys is refused as [`parse_over`] refuses it, with no file or line.
pub fn table_over<C: DeserializeOwned + Serialize>(
    base: &C,
    table: &toml::Table,
) -> Result<C, Box<ConfigError>> {
    match from_table(table.clone(), base) {
        Err(e) if e.problem == Problem::MissingField => {}
        done => return done,
    }
    merged_over(base, [table.clone()])
}

/// The value at the dotted `key` of `table` (`position_pd.kp`,
/// `servos[1].id`, `kp[0][2]`), as [`ConfigError::field`] and
/// [`ConfigError::index`] name it.
pub fn value_at<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut v: Option<&toml::Value> = None;
    for segment in key.split('.') {
        let (name, index) = segment.split_at(segment.find('[').unwrap_or(segment.len()));
        let within = match v {
            None => table,
            Some(v) => v.as_table()?,
        };
        let mut here = within.get(name)?;
        for i in index.split(['[', ']']).filter(|s| !s.is_empty()) {
            here = here.as_array()?.get(i.parse::<usize>().ok()?)?;
        }
        v = Some(here);
    }
    v
}

/// One layer of a partial configuration ([`parse_over`]): a TOML text
/// that sets some keys, and where it came from (named in its errors).
#[derive(Clone, Copy, Debug)]
pub struct Layer<'a> {
    /// The TOML text.
    pub text: &'a str,
    /// A file name, or `--set KEY=VALUE` for one assignment; `None` for a
    /// text without a name (a Python dict).
    pub source: Option<&'a str>,
}

/// The TOML text of one `--set KEY=VALUE` assignment
/// (`position_pd.kp=[30,30,40]`, `solver.kind=osqp`): `KEY = VALUE`, the
/// key dotted as TOML's dotted keys, the value any TOML value, or a bare
/// word (letters, digits, `_`, `-`, `.`) taken as a string.
pub fn set_text(assignment: &str) -> Result<String, Box<ConfigError>> {
    let refuse = |why: &str| {
        let mut e = ConfigError::other(why);
        e.file = Some(format!("--set {assignment}"));
        Box::new(e)
    };
    let Some((key, value)) = assignment.split_once('=') else {
        return Err(refuse("expected KEY=VALUE, e.g. position_pd.kp=[30,30,40]"));
    };
    let (key, value) = (key.trim(), value.trim());
    let bare = |s: &str| {
        !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
    };
    if !key.split('.').all(bare) || key.contains("..") {
        return Err(refuse(
            "the key is a dotted path of bare keys, e.g. position_pd.kp",
        ));
    }
    if value.is_empty() {
        return Err(refuse("no value after `=`"));
    }
    let text = format!("{key} = {value}");
    if toml::from_str::<toml::Table>(&text).is_ok() {
        return Ok(text);
    }
    if bare(value) {
        // A word TOML does not read as a value: a string (`kind=osqp`).
        return Ok(format!("{key} = \"{value}\""));
    }
    Ok(text)
}

/// `top` laid over `base`: tables merge key by key, anything else
/// (numbers, arrays, arrays of tables) replaces. A table whose `kind`
/// (an internally tagged choice, the QP solver's) differs from the
/// base's replaces it whole: the other kind's keys do not carry over.
fn merge(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t))
                if t.get("kind").is_none_or(|kind| b.get("kind") == Some(kind)) =>
            {
                merge(b, t)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// `top` merged into `base` as one layer of a partial configuration is
/// merged into the layers under it ([`parse_over`], [`table_over`]): tables
/// key by key, anything else replaced, a table of another `kind` whole.
pub fn merge_tables(base: &mut toml::Table, top: toml::Table) {
    merge(base, top)
}

/// Whether the dotted `path` (tables, then the key) is set in `table`.
fn sets(table: &toml::Table, path: &[String]) -> bool {
    let mut t = table;
    for (i, segment) in path.iter().enumerate() {
        let (key, _) = split_index(segment);
        match t.get(&key) {
            None => return false,
            Some(_) if i + 1 == path.len() => return true,
            Some(toml::Value::Table(sub)) => t = sub,
            // Inside a replacing value (an array of tables): set here.
            Some(_) => return true,
        }
    }
    true
}

/// The 1-based line of `text` that sets the key `table.key` (or, with no
/// key, the table's header): `key = ` under the table's header, or a
/// dotted `rest.of.path = ` under a header that is a prefix of it (the top
/// level included).
fn locate(text: &str, table: &[String], key: Option<&str>) -> Option<usize> {
    if table.iter().any(|s| s.contains('[')) {
        return None;
    }
    let mut full: Vec<&str> = table.iter().map(String::as_str).collect();
    full.extend(key);
    let mut header: Vec<String> = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if t.starts_with('[') {
            let inner = t.trim_start_matches('[').split(']').next().unwrap_or("");
            header = inner
                .split('.')
                .map(|s| s.trim().trim_matches('"').to_string())
                .filter(|s| !s.is_empty())
                .collect();
            if key.is_none() && header == table {
                return Some(i + 1);
            }
            continue;
        }
        if key.is_none()
            || header.len() > full.len()
            || header.iter().zip(&full).any(|(h, f)| h != f)
        {
            continue;
        }
        let Some((k, _)) = t.split_once('=') else {
            continue;
        };
        let dotted: Vec<&str> = k.split('.').map(|s| s.trim().trim_matches('"')).collect();
        if dotted == full[header.len()..] {
            return Some(i + 1);
        }
    }
    None
}

/// The 1-based line and column of the key `table.key` in `text` (the
/// first character of its line), where a line of its own sets it.
pub fn key_position(text: &str, table: &[String], key: &str) -> Option<(usize, usize)> {
    let line = locate(text, table, Some(key))?;
    Some((line, indent_column(text, line)?))
}

/// Parses `layers` laid over `base` into `C`: a partial configuration
/// that sets some keys over a preset or a vehicle's derived one (`apm
/// --config FILE`, then each `--set`, then Python's dict). Each layer's
/// tables merge key by key into `base` (as `apm config` prints it), the
/// rest replaces ([`merge_tables`]); the result is parsed as a whole, so an
/// unknown key, a wrong type or a solver kind without its keys is refused
/// as from a full text, naming the layer that set it and its line.
///
/// A layer that parses alone as a full configuration is that
/// configuration, as [`parse`] gives it (the base does not matter). A key
/// `apm config` does not print (an optional value that is off) can be
/// set, not unset.
pub fn parse_over<C: DeserializeOwned + Serialize>(
    base: &C,
    layers: &[Layer<'_>],
) -> Result<C, Box<ConfigError>> {
    let is_set = |layer: &Layer<'_>| layer.source.is_some_and(|s| s.starts_with("--set"));
    if let [only] = layers {
        match parse(only.text, only.source, base) {
            Err(e) if e.problem == Problem::MissingField => {}
            // A `--set` is one line of its own making: no line to name.
            Err(mut e) if is_set(only) => {
                e.line = None;
                e.column = None;
                return Err(e);
            }
            done => return done,
        }
    }
    let mut tables = Vec::with_capacity(layers.len());
    for layer in layers {
        let table: toml::Table = toml::from_str(layer.text)
            .map_err(|e| Box::new(describe(&e, layer.text, layer.source, Vec::new(), || None)))?;
        tables.push(table);
    }
    merged_over(base, tables.iter().cloned()).map_err(|mut e| {
        // Name the last layer that set the key at fault, and its line.
        let mut path = e.table.clone();
        path.extend(e.key.clone());
        e.line = None;
        e.column = None;
        // A key no layer set (one the kind a layer chose needs): the last
        // layer that set its table, at the table's header.
        let setter = |path: &[String]| {
            layers
                .iter()
                .zip(&tables)
                .rev()
                .find(|(_, t)| sets(t, path))
                .map(|(layer, _)| layer)
        };
        let found = match setter(&path) {
            Some(layer) => Some((layer, e.key.as_deref())),
            None if !e.table.is_empty() => setter(&e.table).map(|layer| (layer, None)),
            None => None,
        };
        if let Some((layer, key)) = found {
            e.file = layer.source.map(str::to_string);
            e.line = (!is_set(layer))
                .then(|| locate(layer.text, &e.table, key))
                .flatten();
            e.column = e.line.and_then(|l| indent_column(layer.text, l));
        }
        e
    })
}

/// `kp[0][2]` as (`kp`, `[0][2]`).
fn split_index(segment: &str) -> (String, String) {
    match segment.find('[') {
        Some(i) => (segment[..i].to_string(), segment[i..].to_string()),
        None => (segment.to_string(), String::new()),
    }
}

/// The [`ConfigError`] of the TOML error `error` on `text`, at serde's
/// `path` (the keys from the top down; for an unknown key, ending in it
/// unless the table was read through a buffer, as an internally tagged
/// enum's is).
fn describe(
    error: &toml::de::Error,
    text: &str,
    file: Option<&str>,
    mut path: Vec<String>,
    reference: impl FnOnce() -> Option<toml::Value>,
) -> ConfigError {
    let message = error.message().trim().to_string();
    // Where the parser points: 1-based line and byte column.
    let at = error.span().map(|s| {
        let before = &text[..floor_char_boundary(text, s.start)];
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        (
            before.matches('\n').count() + 1,
            before.len() - line_start + 1,
        )
    });
    let line = at.map(|(l, _)| l);
    let mut out = ConfigError {
        file: file.map(str::to_string),
        line,
        column: None,
        table: Vec::new(),
        key: None,
        index: String::new(),
        problem: Problem::Other(
            message
                .lines()
                .map(str::trim)
                .collect::<Vec<_>>()
                .join("; "),
        ),
    };
    if let Some(rest) = message.strip_prefix("unknown field ") {
        let (key, mut expected) = quoted_after_first(rest);
        let key = key.unwrap_or_default();
        if path.last() == Some(&key) {
            path.pop();
        }
        if let Some(r) = reference() {
            for k in reference_keys(&r, &path) {
                if !expected.contains(&k) {
                    expected.push(k);
                }
            }
        }
        out.problem = Problem::UnknownField {
            suggestions: nearest(&key, &expected),
            expected,
        };
        // A table read through a buffer (the solver's) points at its
        // header: the key's own line is below it.
        if let Some(l) = line.filter(|&l| is_header(text, l)) {
            out.line = key_line(text, l, &key).or(line);
        }
        out.key = Some(key);
        out.table = path;
    } else if let Some(rest) = message.strip_prefix("unknown variant ") {
        let (name, expected) = quoted_after_first(rest);
        let name = name.unwrap_or_default();
        out.problem = Problem::UnknownVariant {
            suggestions: nearest(&name, &expected),
            name,
            expected,
        };
        out.key = path.pop();
        out.table = path;
    } else if let Some(rest) = message.strip_prefix("missing field ") {
        let (key, _) = quoted_after_first(rest);
        out.problem = Problem::MissingField;
        // The parser points at the whole table: for the top level, the
        // whole text (no line to name).
        if path.is_empty() {
            out.line = None;
        }
        out.key = key;
        out.table = path;
    } else if path.is_empty() {
        if let Some(l) = line {
            let (table, key) = line_context(text, l);
            out.table = table;
            out.key = key;
        }
    } else if let Some(last) = path.pop() {
        let (key, index) = split_index(&last);
        out.key = Some(key);
        out.index = index;
        out.table = path;
    }
    out.column = match (out.line, at) {
        (Some(l), Some((at_line, column))) if l == at_line => Some(column),
        (Some(l), _) => indent_column(text, l),
        (None, _) => None,
    };
    out
}

#[cfg(test)]
mod tests;
