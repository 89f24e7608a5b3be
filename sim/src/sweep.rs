//! Sweeps: one scenario for every combination of controllers, a grid of
//! configuration values and seeds (a gain sweep, a Monte Carlo over the
//! plant's random streams), one [`Row`] of the scenario's metrics per run.
//!
//! A sweep is planned before anything runs: [`Grid::plan`] checks every
//! name and every grid value against every controller (each value alone,
//! laid over the controller's default configuration as a table, as
//! `--set KEY=VALUE` would lay it), so a misspelt key or a value a controller refuses is one
//! [`SweepError`] before the first simulation, not thousands of failed
//! rows. The [`Plan`]'s runs are self-contained ([`Run`]: names, the
//! levels as typed values, the seed), so they can be shipped to another process
//! or machine (`apm.sweep` with a Dask client) and run there with
//! [`Run::execute`]: a run's row depends on its run alone, never on where
//! or beside what it ran, so it is bit-identical wherever it is computed.
//!
//! The grid file of `apm sweep --grid FILE`:
//!
//! ```toml
//! scenario = "string-pull"
//! controllers = ["paper-compliant", "paper-soft"]
//! seeds = { first = 1, count = 20 }   # or a list: seeds = [1, 2, 3]
//! realism = "lab"                     # or "ideal"; default "lab"
//!
//! [grid]   # configuration keys (as `apm config` prints them) and their levels
//! "translational_admittance.params.stiffness" = [[5.0, 5.0, 5.0], [25.0, 25.0, 25.0]]
//! force_estimator_alpha = [0.05, 0.1, 0.2]
//! ```
//!
//! Runs come controller by controller, then over the grid keys (the first
//! key slowest; a file's keys in sorted order, as TOML tables are), then
//! over the seeds.

use crate::config_text::{self, ConfigError};
use crate::experiment::{parse_realism, ScenarioRequest};
use crate::names::UnknownName;
use crate::registry::{self, BuildError, BuildOptions};
use crate::scenarios;
use apm_plant::Realism;
use core::fmt;
use serde::{Deserialize, Serialize};

/// The most runs one sweep plans (a guard against a grid whose product
/// would not fit in memory, not a limit anyone should meet).
pub const MAX_RUNS: usize = 10_000_000;

/// One configuration key of the grid and its levels.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    /// The dotted key, as `apm config` prints it and `--set` takes it
    /// (`translational_admittance.params.stiffness`).
    pub key: String,
    /// Its values, one TOML value each (a vector key takes arrays).
    pub levels: Vec<toml::Value>,
}

/// What a sweep runs: [`Grid::plan`] checks it and lists its runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// The scenario (see `apm list`).
    pub scenario: String,
    /// Registered controller names, each swept over the whole grid.
    pub controllers: Vec<String>,
    /// The configuration keys swept, in order (the first varies slowest).
    pub params: Vec<Param>,
    /// Seeds of the plant's random streams, each run over the whole grid.
    pub seeds: Vec<u64>,
    /// The plant model.
    pub realism: Realism,
}

/// A grid value as a table column holds it: integers and floats as
/// numbers, booleans, and anything else (a string, an array) as its TOML
/// text.
#[derive(Clone, Debug, PartialEq)]
pub enum Level {
    /// An integer.
    Int(i64),
    /// A float (or an integer among floats).
    Float(f64),
    /// A boolean.
    Bool(bool),
    /// A string (its contents) or an array or table (its TOML text).
    Text(String),
}

/// The type of one grid key's column: every level of a key has one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LevelKind {
    /// 64-bit integers.
    Int,
    /// 64-bit floats.
    Float,
    /// Booleans.
    Bool,
    /// UTF-8 text.
    Text,
}

/// One run of a sweep, self-contained: it can be executed in any process
/// that links this crate ([`Run::execute`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Run {
    /// Its place in the plan (rows are put back in this order).
    pub index: usize,
    /// The scenario.
    pub scenario: String,
    /// The controller.
    pub controller: String,
    /// The run's level of each grid key, in the grid's order: the dotted
    /// key and its value, laid over the controller's configuration as one
    /// table ([`Run::config_table`]), with no text in between.
    pub set: Vec<(String, toml::Value)>,
    /// For each grid key, the index of its level.
    pub levels: Vec<usize>,
    /// The seed.
    pub seed: u64,
    /// The plant model.
    pub realism: Realism,
}

/// A checked sweep: its columns and its runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The scenario.
    pub scenario: &'static str,
    /// The grid keys with their levels as columns hold them.
    pub columns: Vec<(String, LevelKind, Vec<Level>)>,
    /// Every run, in order.
    pub runs: Vec<Run>,
}

/// The scenario's metrics for one run.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// The run's [`Run::index`].
    pub index: usize,
    /// Named metrics, SI units, in the scenario's order; empty when the
    /// run failed ([`Row::error`]).
    pub metrics: Vec<(&'static str, f64)>,
    /// Whether a simulation of the run crashed (its metrics are then from
    /// a flight that ended early).
    pub crashed: bool,
    /// Outer steps at which the controller refused its input.
    pub rejected_steps: u64,
    /// Outer steps at which it returned a non-finite command.
    pub nonfinite_commands: u64,
    /// Simulated seconds.
    pub sim_s: f64,
    /// Why the run has no metrics (a configuration refused only in
    /// combination, a failed simulation); `None` when it ran.
    pub error: Option<String>,
}

impl Row {
    /// The row of run `index` that ran to `outcome`.
    fn of_outcome(index: usize, outcome: scenarios::Outcome) -> Self {
        Self {
            index,
            crashed: outcome.crashed(),
            rejected_steps: outcome.rejected_steps,
            nonfinite_commands: outcome.nonfinite_commands,
            sim_s: outcome.sim_s,
            metrics: outcome.metrics,
            error: None,
        }
    }
}

/// Why a sweep cannot be planned. Nothing has run when one is returned.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The grid file does not parse, or has a key it does not take.
    #[error("{0}")]
    File(Box<ConfigError>),
    /// No scenario has this name.
    #[error("unknown scenario '{name}' (known: {known})")]
    UnknownScenario {
        /// The name given.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// No registered controller has this name.
    #[error("unknown controller '{name}' (known: {known})")]
    UnknownController {
        /// The name given.
        name: String,
        /// The registered names, comma-separated.
        known: String,
    },
    /// Not `lab` or `ideal`.
    #[error("{0}")]
    Realism(UnknownName),
    /// A list that must not be empty is.
    #[error("no {0} to sweep")]
    Empty(&'static str),
    /// A controller, seed or key listed twice.
    #[error("{what} '{name}' is listed twice")]
    Repeated {
        /// `controller`, `seed` or `grid key`.
        what: &'static str,
        /// The repeated entry.
        name: String,
    },
    /// A grid key with no levels.
    #[error("grid key `{0}` has no levels")]
    NoLevels(String),
    /// A grid key whose levels are of different kinds.
    #[error("grid key `{key}`: level {index} ({level}) is not of the kind of the first ({first})")]
    MixedLevels {
        /// The key.
        key: String,
        /// The 0-based index of the odd level.
        index: usize,
        /// Its TOML text.
        level: String,
        /// The first level's TOML text.
        first: String,
    },
    /// A grid value a controller refuses (an unknown key, a wrong type, a
    /// value out of range).
    #[error("grid key `{key}` = {level} for {controller}: {error}")]
    Level {
        /// The key.
        key: String,
        /// The level's TOML text.
        level: String,
        /// The controller that refused it.
        controller: &'static str,
        /// Its refusal.
        error: BuildError,
    },
    /// More runs than [`MAX_RUNS`].
    #[error("the grid has more than {max} runs")]
    TooMany {
        /// [`MAX_RUNS`].
        max: usize,
    },
}

impl SweepError {
    /// The grid key the error is about, where it is about one.
    pub fn key(&self) -> Option<&str> {
        match self {
            SweepError::NoLevels(key)
            | SweepError::MixedLevels { key, .. }
            | SweepError::Level { key, .. } => Some(key),
            SweepError::Repeated {
                what: "grid key",
                name,
            } => Some(name),
            _ => None,
        }
    }
}

/// A [`SweepError`] in a grid file, with the file and where in it.
#[derive(Debug, thiserror::Error)]
pub struct GridFileError {
    /// The file.
    pub file: String,
    /// 1-based line and column of the key at fault, where one is found.
    pub at: Option<(usize, usize)>,
    /// The refusal.
    pub error: Box<SweepError>,
}

impl fmt::Display for GridFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.error.as_ref(), self.at) {
            // A parse error names its own file and position.
            (SweepError::File(e), _) => write!(f, "{e}"),
            (e, Some((line, column))) => write!(f, "{}:{line}:{column}: {e}", self.file),
            (e, None) => write!(f, "{}: {e}", self.file),
        }
    }
}

/// `seeds = [1, 2]` or `seeds = { first = 1, count = 20 }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
enum SeedsFile {
    List(Vec<u64>),
    Range { first: u64, count: u64 },
}

/// The grid file's keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    scenario: String,
    controllers: Vec<String>,
    seeds: SeedsFile,
    #[serde(default)]
    realism: Option<String>,
    #[serde(default)]
    grid: toml::Table,
}

impl Level {
    /// The column value of a TOML value.
    pub fn of(value: &toml::Value) -> Level {
        match value {
            toml::Value::Integer(i) => Level::Int(*i),
            toml::Value::Float(x) => Level::Float(*x),
            toml::Value::Boolean(b) => Level::Bool(*b),
            toml::Value::String(s) => Level::Text(s.clone()),
            other => Level::Text(other.to_string()),
        }
    }

    /// Its kind.
    pub fn kind(&self) -> LevelKind {
        match self {
            Level::Int(_) => LevelKind::Int,
            Level::Float(_) => LevelKind::Float,
            Level::Bool(_) => LevelKind::Bool,
            Level::Text(_) => LevelKind::Text,
        }
    }
}

impl Grid {
    /// The grid file's text (`file` names it in errors), checked as
    /// [`Grid::plan_toml`] checks it.
    pub fn from_toml(text: &str, file: &str) -> Result<Grid, GridFileError> {
        Self::plan_toml(text, file).map(|(grid, _)| grid)
    }

    /// The grid file's text (`file` names it in errors) and its plan
    /// ([`Grid::plan`]): every refusal names the file, and the line and
    /// column of the key at fault.
    pub fn plan_toml(text: &str, file: &str) -> Result<(Grid, Plan), GridFileError> {
        let at_key = |table: &[&str], key: &str| {
            let table: Vec<String> = table.iter().map(|s| s.to_string()).collect();
            config_text::key_position(text, &table, key)
        };
        let fail = |at, error| GridFileError {
            file: file.to_string(),
            at,
            error: Box::new(error),
        };
        let reference = GridFile {
            scenario: String::new(),
            controllers: Vec::new(),
            seeds: SeedsFile::List(Vec::new()),
            realism: Some(Realism::default().as_str().into()),
            grid: toml::Table::new(),
        };
        let parsed: GridFile = config_text::parse(text, Some(file), &reference)
            .map_err(|e| fail(None, SweepError::File(e)))?;
        let seeds = match parsed.seeds {
            SeedsFile::List(list) => list,
            SeedsFile::Range { first, count } => {
                let end = first
                    .checked_add(count)
                    .filter(|_| count as u128 <= MAX_RUNS as u128)
                    .ok_or_else(|| {
                        fail(at_key(&[], "seeds"), SweepError::TooMany { max: MAX_RUNS })
                    })?;
                (first..end).collect()
            }
        };
        let realism = match parsed.realism.as_deref() {
            None => Realism::default(),
            Some(name) => parse_realism(name)
                .map_err(|e| fail(at_key(&[], "realism"), SweepError::Realism(e)))?,
        };
        let params = parsed
            .grid
            .into_iter()
            .map(|(key, levels)| match levels {
                toml::Value::Array(levels) => Ok(Param { key, levels }),
                // One value: a grid of one level.
                one => Ok(Param {
                    key,
                    levels: vec![one],
                }),
            })
            .collect::<Result<Vec<_>, GridFileError>>()?;
        let grid = Grid {
            scenario: parsed.scenario,
            controllers: parsed.controllers,
            params,
            seeds,
            realism,
        };
        // Planned here, to place a refusal at its key.
        let plan = grid.plan().map_err(|error| {
            let at = match &error {
                SweepError::UnknownScenario { .. } => at_key(&[], "scenario"),
                SweepError::UnknownController { .. }
                | SweepError::Empty("controllers")
                | SweepError::Repeated {
                    what: "controller", ..
                } => at_key(&[], "controllers"),
                SweepError::Empty("seeds") | SweepError::Repeated { what: "seed", .. } => {
                    at_key(&[], "seeds")
                }
                // A dotted key (`"a.b.c" = [...]`, quoted or not) is
                // found as the last part under the table of the others,
                // as the config loader finds one.
                e => e.key().and_then(|k| {
                    let mut path: Vec<&str> = vec!["grid"];
                    path.extend(k.split('.'));
                    let last = path.pop()?;
                    at_key(&path, last)
                }),
            };
            fail(at, error)
        })?;
        Ok((grid, plan))
    }

    /// Every check, then every run: the names, no empty or repeated
    /// list, one kind of level per key, and each level of each key built
    /// alone into each controller's configuration (so a key a controller
    /// does not have, or a value it refuses, stops the sweep here). No
    /// simulation runs.
    pub fn plan(&self) -> Result<Plan, SweepError> {
        let scenario = scenarios::find(&self.scenario).ok_or_else(|| {
            let names: Vec<_> = scenarios::all().iter().map(|s| s.name).collect();
            SweepError::UnknownScenario {
                name: self.scenario.clone(),
                known: names.join(", "),
            }
        })?;
        if self.controllers.is_empty() {
            return Err(SweepError::Empty("controllers"));
        }
        let mut entries = Vec::with_capacity(self.controllers.len());
        for name in &self.controllers {
            let entry = registry::find(name).ok_or_else(|| SweepError::UnknownController {
                name: name.clone(),
                known: registry::names().join(", "),
            })?;
            if entries
                .iter()
                .any(|e: &&registry::Entry| e.name == entry.name)
            {
                return Err(SweepError::Repeated {
                    what: "controller",
                    name: name.clone(),
                });
            }
            entries.push(entry);
        }
        if self.seeds.is_empty() {
            return Err(SweepError::Empty("seeds"));
        }
        for (i, seed) in self.seeds.iter().enumerate() {
            if self.seeds[..i].contains(seed) {
                return Err(SweepError::Repeated {
                    what: "seed",
                    name: seed.to_string(),
                });
            }
        }
        let mut columns = Vec::with_capacity(self.params.len());

        for (i, p) in self.params.iter().enumerate() {
            if self.params[..i].iter().any(|q| q.key == p.key) {
                return Err(SweepError::Repeated {
                    what: "grid key",
                    name: p.key.clone(),
                });
            }
            let (kind, levels) = column(p)?;
            for value in &p.levels {
                let table = level_table(&p.key, value);
                for entry in &entries {
                    let options = BuildOptions {
                        config_table: Some(table.clone()),
                        ..BuildOptions::default()
                    };
                    if let Err(error) = entry.build(&options) {
                        return Err(SweepError::Level {
                            key: p.key.clone(),
                            level: value.to_string(),
                            controller: entry.name,
                            error,
                        });
                    }
                }
            }
            columns.push((p.key.clone(), kind, levels));
        }
        let combinations = self
            .params
            .iter()
            .try_fold(1usize, |n, p| n.checked_mul(p.levels.len()));
        let total = combinations
            .and_then(|n| n.checked_mul(entries.len()))
            .and_then(|n| n.checked_mul(self.seeds.len()))
            .filter(|&n| n <= MAX_RUNS)
            .ok_or(SweepError::TooMany { max: MAX_RUNS })?;
        let mut runs = Vec::with_capacity(total);
        let mut levels = vec![0usize; self.params.len()];
        for entry in &entries {
            levels.iter_mut().for_each(|l| *l = 0);
            loop {
                for &seed in &self.seeds {
                    runs.push(Run {
                        index: runs.len(),
                        scenario: scenario.name.to_string(),
                        controller: entry.name.to_string(),
                        set: levels
                            .iter()
                            .zip(&self.params)
                            .map(|(&l, p)| (p.key.clone(), p.levels[l].clone()))
                            .collect(),
                        levels: levels.clone(),
                        seed,
                        realism: self.realism,
                    });
                }
                // The next combination, the last key fastest.
                let mut k = levels.len();
                loop {
                    if k == 0 {
                        break;
                    }
                    k -= 1;
                    levels[k] += 1;
                    if levels[k] < self.params[k].levels.len() {
                        break;
                    }
                    levels[k] = 0;
                }
                if levels.iter().all(|&l| l == 0) {
                    break;
                }
            }
        }
        Ok(Plan {
            scenario: scenario.name,
            columns,
            runs,
        })
    }
}

/// The table of one grid level: the dotted `key`
/// (`translational_admittance.params.stiffness`) as nested tables, holding
/// `value` (what `--set KEY=VALUE` reads its text into).
pub fn level_table(key: &str, value: &toml::Value) -> toml::Table {
    let mut parts = key.rsplit('.');
    let mut table = toml::Table::new();
    table.insert(parts.next().unwrap_or(key).to_string(), value.clone());
    for part in parts {
        let mut outer = toml::Table::new();
        outer.insert(part.to_string(), toml::Value::Table(table));
        table = outer;
    }
    table
}

/// A key's levels as a column: one kind (integers among floats are
/// floats), or [`SweepError::MixedLevels`].
fn column(p: &Param) -> Result<(LevelKind, Vec<Level>), SweepError> {
    let Some(first) = p.levels.first() else {
        return Err(SweepError::NoLevels(p.key.clone()));
    };
    let mut levels: Vec<Level> = p.levels.iter().map(Level::of).collect();
    let numeric = |l: &Level| matches!(l, Level::Int(_) | Level::Float(_));
    let kind = if levels.iter().all(numeric) {
        if levels.iter().all(|l| l.kind() == LevelKind::Int) {
            LevelKind::Int
        } else {
            for l in &mut levels {
                if let Level::Int(i) = *l {
                    *l = Level::Float(i as f64);
                }
            }
            LevelKind::Float
        }
    } else {
        let kind = levels[0].kind();
        // Text holds strings and arrays alike; an array level beside a
        // string level is still a mistake.
        let shape = |v: &toml::Value| core::mem::discriminant(v);
        if let Some(index) = (0..levels.len())
            .find(|&i| levels[i].kind() != kind || shape(&p.levels[i]) != shape(first))
        {
            return Err(SweepError::MixedLevels {
                key: p.key.clone(),
                index,
                level: p.levels[index].to_string(),
                first: first.to_string(),
            });
        }
        kind
    };
    Ok((kind, levels))
}

impl Run {
    /// The run's levels as one partial configuration: each key's
    /// [`level_table`] merged in the grid's order
    /// ([`config_text::merge_tables`], as successive `--set` layers merge).
    pub fn config_table(&self) -> toml::Table {
        let mut table = toml::Table::new();
        for (key, value) in &self.set {
            config_text::merge_tables(&mut table, level_table(key, value));
        }
        table
    }

    /// Runs it: the scenario for the controller with the run's levels
    /// over its configuration ([`Run::config_table`], as a table) and the
    /// run's seed. A run that
    /// fails gives a row with [`Row::error`] set, not an error: one run
    /// must not end a sweep of thousands.
    pub fn execute(&self) -> Row {
        let mut request = ScenarioRequest::new(self.scenario.clone(), self.controller.clone());
        request.seed = self.seed;
        request.realism = self.realism;
        if !self.set.is_empty() {
            request.config_table = Some(self.config_table());
        }
        match request.run() {
            Ok(outcome) => Row::of_outcome(self.index, outcome),
            Err(e) => Row {
                index: self.index,
                metrics: Vec::new(),
                crashed: false,
                rejected_steps: 0,
                nonfinite_commands: 0,
                sim_s: 0.0,
                error: Some(e.to_string()),
            },
        }
    }
}

impl Plan {
    /// Every run on up to `threads` threads, rows in the runs' order;
    /// `done` is called once per finished row, from the worker threads.
    pub fn execute(&self, threads: usize, done: &(dyn Fn(&Row) + Sync)) -> Vec<Row> {
        crate::pool::map(&self.runs, threads, |run| {
            let row = run.execute();
            done(&row);
            row
        })
    }

    /// The metric columns of `rows`: every name in first-seen order.
    pub fn metric_names(rows: &[Row]) -> Vec<&'static str> {
        let mut names: Vec<&'static str> = Vec::new();
        for row in rows {
            for (name, _) in &row.metrics {
                if !names.contains(name) {
                    names.push(name);
                }
            }
        }
        names
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Grid {
        Grid {
            scenario: "string-pull".into(),
            controllers: vec!["paper-compliant".into(), "paper-soft".into()],
            params: vec![
                Param {
                    key: "translational_admittance.params.stiffness".into(),
                    levels: vec![
                        toml::Value::try_from([5.0, 5.0, 5.0]).unwrap(),
                        toml::Value::try_from([25.0, 25.0, 25.0]).unwrap(),
                    ],
                },
                Param {
                    key: "force_estimator_alpha".into(),
                    levels: vec![toml::Value::Float(0.1), toml::Value::Integer(1)],
                },
            ],
            seeds: vec![3, 1],
            realism: Realism::Lab,
        }
    }

    #[test]
    fn runs_come_controller_then_first_key_then_seed() {
        let plan = grid().plan().unwrap();
        assert_eq!(plan.runs.len(), 2 * 2 * 2 * 2);
        let r = &plan.runs[5];
        assert_eq!(r.index, 5);
        assert_eq!(r.controller, "paper-compliant");
        // 5 = stiffness level 1, alpha level 0, seed index 1.
        assert_eq!(r.levels, [1, 0]);
        assert_eq!(r.seed, 1);
        assert_eq!(
            r.set,
            [
                (
                    "translational_admittance.params.stiffness".to_string(),
                    toml::Value::try_from([25.0, 25.0, 25.0]).unwrap()
                ),
                ("force_estimator_alpha".to_string(), toml::Value::Float(0.1))
            ]
        );
        let table = r.config_table();
        assert_eq!(
            table["translational_admittance"]["params"]["stiffness"],
            toml::Value::try_from([25.0, 25.0, 25.0]).unwrap()
        );
        assert_eq!(table["force_estimator_alpha"], toml::Value::Float(0.1));
        assert_eq!(table.len(), 2);
        assert_eq!(plan.runs[8].controller, "paper-soft");
        assert_eq!(plan.runs[8].levels, [0, 0]);
        // An integer among floats is a float column.
        assert_eq!(plan.columns[1].1, LevelKind::Float);
        assert_eq!(plan.columns[1].2, [Level::Float(0.1), Level::Float(1.0)]);
        assert_eq!(plan.columns[0].1, LevelKind::Text);
        assert_eq!(plan.columns[0].2[0], Level::Text("[5.0, 5.0, 5.0]".into()));
    }

    #[test]
    fn no_grid_is_one_run_per_controller_and_seed() {
        let mut g = grid();
        g.params.clear();
        let plan = g.plan().unwrap();
        assert_eq!(plan.runs.len(), 4);
        assert!(plan.runs.iter().all(|r| r.set.is_empty()));
    }

    #[test]
    fn a_row_is_the_scenario_run_with_the_runs_assignments() {
        let plan = grid().plan().unwrap();
        let soft = plan.runs[1].execute();
        let stiff = plan.runs[5].execute();
        assert_eq!(soft.error, None);
        let shift = |row: &Row| {
            row.metrics
                .iter()
                .find(|(n, _)| *n == "steady_reference_shift_y_m")
                .map(|(_, v)| *v)
                .unwrap()
        };
        // F / K_v: 3 N over K_v 5 against 25, within the estimator's bias.
        let ratio = shift(&soft) / shift(&stiff);
        assert!((ratio - 5.0).abs() < 0.5, "{ratio}");
        // Deterministic per run, whatever else runs beside it.
        let again = plan.execute(2, &|_| {});
        assert_eq!(again[1], soft);
        assert_eq!(again[5], stiff);
        assert!(again.iter().enumerate().all(|(i, r)| r.index == i));
        assert_eq!(Plan::metric_names(&again)[0], soft.metrics[0].0);
    }

    /// A run as it was executed before the levels were typed: each level
    /// as the text `--set KEY=VALUE`.
    fn row_of_text(run: &Run) -> Row {
        let mut request = ScenarioRequest::new(run.scenario.clone(), run.controller.clone());
        request.seed = run.seed;
        request.realism = run.realism;
        request.config_set = run.set.iter().map(|(k, v)| format!("{k}={v}")).collect();
        Row::of_outcome(run.index, request.run().unwrap())
    }

    /// A row with its floats as bit patterns (NaN equal to itself).
    fn bits(row: &Row) -> (Vec<(&'static str, u64)>, bool, u64, u64, u64) {
        (
            row.metrics.iter().map(|(n, v)| (*n, v.to_bits())).collect(),
            row.crashed,
            row.rejected_steps,
            row.nonfinite_commands,
            row.sim_s.to_bits(),
        )
    }

    #[test]
    fn typed_levels_give_the_rows_of_the_text_assignments_bit_for_bit() {
        let mut g = grid();
        g.params[0].levels.truncate(1);
        g.params.push(Param {
            key: "thrust.max_thrust_n".into(),
            levels: vec![toml::Value::Float(60.0)],
        });
        g.seeds = vec![2];
        let plan = g.plan().unwrap();
        assert_eq!(plan.runs.len(), 4);
        for (run, row) in plan.runs.iter().zip(plan.execute(2, &|_| {})) {
            assert_eq!(row.error, None);
            assert_eq!(bits(&row), bits(&row_of_text(run)), "run {}", run.index);
        }
    }

    #[test]
    fn a_bad_typed_key_is_refused_as_its_text_assignment_was() {
        let mut g = grid();
        g.params[1].key = "force_estimator_alpa".into();
        g.params.push(Param {
            key: "position_pd.kq".into(),
            levels: vec![toml::Value::Float(1.0)],
        });
        let SweepError::Level {
            error: BuildError::Config(typed),
            ..
        } = g.plan().unwrap_err()
        else {
            panic!("not a configuration refusal")
        };
        let entry = registry::find("paper-compliant").unwrap();
        for (key, value, typed) in [
            ("force_estimator_alpa", "0.1", Some(typed)),
            ("position_pd.kq", "1.0", None),
            ("force_estimator_alpha", "\"x\"", None),
            (
                "translational_admittance.params.stiffness",
                "[5.0, 5.0]",
                None,
            ),
        ] {
            let text = entry.build(&BuildOptions {
                config_set: vec![format!("{key}={value}")],
                ..BuildOptions::default()
            });
            let Err(BuildError::Config(mut text)) = text else {
                panic!("{key}: not refused")
            };
            let typed = typed.unwrap_or_else(|| {
                let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
                    .unwrap()
                    .remove("v")
                    .unwrap();
                match entry.build(&BuildOptions {
                    config_table: Some(level_table(key, &value)),
                    ..BuildOptions::default()
                }) {
                    Err(BuildError::Config(e)) => e,
                    _ => panic!("{key}: not refused"),
                }
            });
            // The same refusal, the key, the nearest known one, the
            // value; only the `--set` text's name is gone.
            assert_eq!(text.file.take(), Some(format!("--set {key}={value}")));
            text.line = None;
            text.column = None;
            assert_eq!(typed.to_string(), text.to_string(), "{key}");
            assert_eq!(typed.key, text.key);
            assert_eq!(typed.table, text.table);
        }
    }

    #[test]
    fn every_refusal_comes_before_anything_runs() {
        let mut g = grid();
        g.params[1].key = "force_estimator_alpa".into();
        let e = g.plan().unwrap_err();
        assert_eq!(e.key(), Some("force_estimator_alpa"));
        let text = e.to_string();
        assert!(
            text.starts_with("grid key `force_estimator_alpa` = 0.1 for paper-compliant: "),
            "{text}"
        );
        assert!(text.contains("force_estimator_alpha"), "{text}");

        let mut g = grid();
        g.params[1].levels = vec![toml::Value::Float(-0.5)];
        let e = g.plan().unwrap_err();
        assert!(matches!(e, SweepError::Level { .. }), "{e}");

        let mut g = grid();
        g.params[0].levels.push(toml::Value::String("x".into()));
        let e = g.plan().unwrap_err();
        assert_eq!(
            e.to_string(),
            "grid key `translational_admittance.params.stiffness`: level 2 (\"x\") is not of the kind of the first ([5.0, 5.0, 5.0])"
        );

        let mut g = grid();
        g.seeds = vec![1, 2, 1];
        assert_eq!(
            g.plan().unwrap_err().to_string(),
            "seed '1' is listed twice"
        );
        g.seeds.clear();
        assert_eq!(g.plan().unwrap_err().to_string(), "no seeds to sweep");
        let mut g = grid();
        g.controllers.push("paper-soft".into());
        assert!(matches!(g.plan(), Err(SweepError::Repeated { .. })));
        g.controllers = vec!["paper-sfot".into()];
        assert!(matches!(
            g.plan(),
            Err(SweepError::UnknownController { .. })
        ));
        let mut g = grid();
        g.scenario = "string".into();
        assert!(matches!(g.plan(), Err(SweepError::UnknownScenario { .. })));
        let mut g = grid();
        g.params[1].levels.clear();
        assert_eq!(
            g.plan().unwrap_err().to_string(),
            "grid key `force_estimator_alpha` has no levels"
        );
    }

    #[test]
    fn the_grid_file_names_its_line_and_column() {
        let text = "scenario = \"string-pull\"\ncontrollers = [\"paper-compliant\"]\nseeds = { first = 4, count = 3 }\n\n[grid]\nforce_estimator_alpha = [0.05, 0.2]\n";
        let g = Grid::from_toml(text, "g.toml").unwrap();
        assert_eq!(g.seeds, [4, 5, 6]);
        assert_eq!(g.params[0].key, "force_estimator_alpha");
        assert_eq!(g.realism, Realism::Lab);
        assert_eq!(g.plan().unwrap().runs.len(), 6);

        let bad = text.replace("force_estimator_alpha", "force_alpha");
        let e = Grid::from_toml(&bad, "g.toml").unwrap_err();
        assert_eq!(e.at, Some((6, 1)));
        assert!(
            e.to_string()
                .starts_with("g.toml:6:1: grid key `force_alpha` = 0.05"),
            "{e}"
        );
        let dotted = text.replace(
            "force_estimator_alpha = [0.05, 0.2]",
            "\"translational_admittance.params.stifness\" = [[5.0, 5.0, 5.0]]",
        );
        let e = Grid::from_toml(&dotted, "g.toml").unwrap_err();
        assert_eq!(e.at, Some((6, 1)), "{e}");
        let bad = text.replace("paper-compliant", "paper");
        let e = Grid::from_toml(&bad, "g.toml").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("g.toml:2:1: unknown controller 'paper'"),
            "{e}"
        );
        let bad = text.replace("seeds", "seed");
        let e = Grid::from_toml(&bad, "g.toml").unwrap_err();
        assert!(e.to_string().starts_with("g.toml:3:"), "{e}");
        assert!(e.to_string().contains("seeds"), "{e}");
        let bad = format!("{text}\nrealism = \"real\"\n")
            .replace("[grid]\n", "")
            .replace("force_estimator_alpha = [0.05, 0.2]\n", "");
        let e = Grid::from_toml(&bad, "g.toml").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("g.toml:6:1: unknown realism 'real'"),
            "{e}"
        );
    }
}
