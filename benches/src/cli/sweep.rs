//! `apm sweep --grid FILE --out FILE.parquet`: one scenario over
//! controllers × a grid of configuration values × seeds
//! ([`apm_sim::sweep`]), on this machine's threads with the progress bar,
//! one Parquet row per run. Python's `apm.sweep` runs the same plan (and
//! can run it on a Dask cluster); its DataFrame and this file hold the same
//! columns and the same values, bit for bit.
//!
//! The columns, in order: `run` (the run's index in the plan), `scenario`,
//! `controller`, `seed`, each grid key (int64, float64, boolean or UTF-8:
//! an array level as its TOML text), each metric of the scenario
//! (float64, NaN where the run failed), `crashed`, `rejected_steps`,
//! `nonfinite_commands`, `sim_s` and `error` (UTF-8, null where the run
//! ran). No wall-clock column: the file is a function of the grid alone.
//! The file's key-value metadata holds the `apm` version and the grid
//! file's text.

use crate::progress;
use apm_sim::sweep::{Grid, GridFileError, Level, LevelKind, Plan, Row};
use parquet::basic::{LogicalType, Repetition, Type as Physical};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `apm sweep`.
#[derive(clap::Args, Debug, Clone)]
#[command(after_help = "The grid file:
  scenario = \"string-pull\"
  controllers = [\"paper-compliant\", \"paper-soft\"]
  seeds = { first = 1, count = 20 }   # or seeds = [1, 2, 3]
  realism = \"lab\"                     # or \"ideal\"
  [grid]                              # configuration keys (apm config) and their levels
  force_estimator_alpha = [0.05, 0.1, 0.2]
  \"translational_admittance.params.stiffness\" = [[5.0, 5.0, 5.0], [25.0, 25.0, 25.0]]
Every key and level is checked against every controller before the first run.")]
pub struct SweepArgs {
    /// The grid file (TOML).
    #[arg(long, value_name = "FILE")]
    pub grid: PathBuf,
    /// The Parquet file written, one row per run (replaced whole, only
    /// once every run is done).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Worker threads (default: the available cores); the file does not
    /// depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// The summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Why `apm sweep` failed.
#[derive(Debug, thiserror::Error)]
pub enum SweepCliError {
    /// The grid file cannot be read.
    #[error("{path}: {error}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        error: std::io::Error,
    },
    /// The grid refused (exit status 2).
    #[error("{0}")]
    Grid(#[from] GridFileError),
    /// `--threads 0`.
    #[error("--threads must be at least 1")]
    Threads,
    /// The Parquet file cannot be written.
    #[error("{path}: {error}")]
    Write {
        /// The file.
        path: String,
        /// Why.
        error: String,
    },
    /// A seed past i64 (Parquet's and pandas' integers).
    #[error("seed {0} does not fit a signed 64-bit column")]
    Seed(u64),
    /// Writing the summary failed.
    #[error("stdout: {0}")]
    Stdout(#[from] std::io::Error),
}

impl SweepCliError {
    /// `apm`'s exit status: 2 for input, 1 for I/O.
    pub fn exit_code(&self) -> u8 {
        match self {
            SweepCliError::Grid(_) | SweepCliError::Threads | SweepCliError::Seed(_) => 2,
            SweepCliError::Read { .. } => 2,
            SweepCliError::Write { .. } | SweepCliError::Stdout(_) => 1,
        }
    }
}

/// `apm sweep`.
pub fn sweep(args: &SweepArgs, out: &mut impl Write) -> Result<(), SweepCliError> {
    let threads = match args.threads {
        Some(0) => return Err(SweepCliError::Threads),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(2, |n| n.get()),
    };
    let path = args.grid.display().to_string();
    let text = std::fs::read_to_string(&args.grid).map_err(|error| SweepCliError::Read {
        path: path.clone(),
        error,
    })?;
    let (_, plan) = Grid::plan_toml(&text, &path)?;
    if let Some(run) = plan.runs.iter().find(|r| i64::try_from(r.seed).is_err()) {
        return Err(SweepCliError::Seed(run.seed));
    }
    let bar = progress::Bar::new(plan.runs.len(), "sweep");
    let start = std::time::Instant::now();
    let rows = plan.execute(threads, &|row: &Row| bar.inc(&format!("run {}", row.index)));
    bar.finish();
    let wall_s = start.elapsed().as_secs_f64();
    write_parquet(&args.out, &plan, &rows, &text).map_err(|error| SweepCliError::Write {
        path: args.out.display().to_string(),
        error,
    })?;
    let crashed = rows.iter().filter(|r| r.crashed).count();
    let failed = rows.iter().filter(|r| r.error.is_some()).count();
    let rate = rows.len() as f64 / wall_s.max(1e-9);
    if args.json {
        let summary = serde_json::json!({
            "runs": rows.len(),
            "crashed": crashed,
            "failed": failed,
            "threads": threads,
            "wall_s": wall_s,
            "runs_per_s": rate,
            "out": args.out.display().to_string(),
        });
        writeln!(out, "{summary}")?;
    } else {
        writeln!(
            out,
            "{} runs of {} ({crashed} crashed, {failed} failed) in {wall_s:.2} s on {threads} threads ({rate:.1} runs/s): {}",
            rows.len(),
            plan.scenario,
            args.out.display()
        )?;
    }
    out.flush()?;
    Ok(())
}

/// One Parquet column: its name and values.
enum Column {
    Int(Vec<i64>),
    Float(Vec<f64>),
    Bool(Vec<bool>),
    Text(Vec<String>),
    /// Null where `None`.
    OptionalText(Vec<Option<String>>),
}

/// The columns of the module's table, in order.
fn columns(plan: &Plan, rows: &[Row]) -> Result<Vec<(String, Column)>, String> {
    let runs = &plan.runs;
    let mut cols = vec![
        (
            "run".to_string(),
            Column::Int(runs.iter().map(|r| r.index as i64).collect()),
        ),
        (
            "scenario".into(),
            Column::Text(runs.iter().map(|r| r.scenario.clone()).collect()),
        ),
        (
            "controller".into(),
            Column::Text(runs.iter().map(|r| r.controller.clone()).collect()),
        ),
        (
            "seed".into(),
            // Checked to fit before the runs.
            Column::Int(runs.iter().map(|r| r.seed as i64).collect()),
        ),
    ];
    for (k, (key, kind, levels)) in plan.columns.iter().enumerate() {
        let mut col = match kind {
            LevelKind::Int => Column::Int(Vec::with_capacity(runs.len())),
            LevelKind::Float => Column::Float(Vec::with_capacity(runs.len())),
            LevelKind::Bool => Column::Bool(Vec::with_capacity(runs.len())),
            LevelKind::Text => Column::Text(Vec::with_capacity(runs.len())),
        };
        for run in runs {
            match (&mut col, &levels[run.levels[k]]) {
                (Column::Int(v), Level::Int(i)) => v.push(*i),
                (Column::Float(v), Level::Float(x)) => v.push(*x),
                (Column::Bool(v), Level::Bool(b)) => v.push(*b),
                (Column::Text(v), Level::Text(s)) => v.push(s.clone()),
                (_, level) => {
                    return Err(format!(
                        "grid key `{key}`: level {level:?} is not of its column's kind {kind:?}"
                    ))
                }
            }
        }
        cols.push((key.clone(), col));
    }
    for name in Plan::metric_names(rows) {
        let values = rows
            .iter()
            .map(|row| {
                row.metrics
                    .iter()
                    .find(|(n, _)| *n == name)
                    .map_or(f64::NAN, |(_, v)| *v)
            })
            .collect();
        cols.push((name.to_string(), Column::Float(values)));
    }
    cols.push((
        "crashed".into(),
        Column::Bool(rows.iter().map(|r| r.crashed).collect()),
    ));
    cols.push((
        "rejected_steps".into(),
        Column::Int(rows.iter().map(|r| r.rejected_steps as i64).collect()),
    ));
    cols.push((
        "nonfinite_commands".into(),
        Column::Int(rows.iter().map(|r| r.nonfinite_commands as i64).collect()),
    ));
    cols.push((
        "sim_s".into(),
        Column::Float(rows.iter().map(|r| r.sim_s).collect()),
    ));
    cols.push((
        "error".into(),
        Column::OptionalText(rows.iter().map(|r| r.error.clone()).collect()),
    ));
    Ok(cols)
}

/// The table as one row group of an uncompressed Parquet file at `path`,
/// written beside it and renamed into place.
fn write_parquet(
    path: &std::path::Path,
    plan: &Plan,
    rows: &[Row],
    grid_text: &str,
) -> Result<(), String> {
    let cols = columns(plan, rows)?;
    let fields = cols
        .iter()
        .map(|(name, col)| {
            let (physical, logical, repetition) = match col {
                Column::Int(_) => (Physical::INT64, None, Repetition::REQUIRED),
                Column::Float(_) => (Physical::DOUBLE, None, Repetition::REQUIRED),
                Column::Bool(_) => (Physical::BOOLEAN, None, Repetition::REQUIRED),
                Column::Text(_) => (
                    Physical::BYTE_ARRAY,
                    Some(LogicalType::String),
                    Repetition::REQUIRED,
                ),
                Column::OptionalText(_) => (
                    Physical::BYTE_ARRAY,
                    Some(LogicalType::String),
                    Repetition::OPTIONAL,
                ),
            };
            Type::primitive_type_builder(name, physical)
                .with_logical_type(logical)
                .with_repetition(repetition)
                .build()
                .map(Arc::new)
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    let schema = Type::group_type_builder("apm_sweep")
        .with_fields(fields)
        .build()
        .map_err(|e| e.to_string())?;
    let props = WriterProperties::builder()
        .set_created_by(format!("apm {}", env!("CARGO_PKG_VERSION")))
        .set_key_value_metadata(Some(vec![
            KeyValue::new("apm.version".into(), env!("CARGO_PKG_VERSION").to_string()),
            KeyValue::new("apm.grid".into(), grid_text.to_string()),
        ]))
        .build();
    let tmp = path.with_extension("parquet.partial");
    let file = std::fs::File::create(&tmp).map_err(|e| e.to_string())?;
    let written = (|| -> Result<(), parquet::errors::ParquetError> {
        let mut writer = SerializedFileWriter::new(file, Arc::new(schema), Arc::new(props))?;
        let mut group = writer.next_row_group()?;
        let mut cols = cols.into_iter();
        while let Some(mut column) = group.next_column()? {
            let Some((_, col)) = cols.next() else {
                break;
            };
            match col {
                Column::Int(v) => {
                    column.typed::<Int64Type>().write_batch(&v, None, None)?;
                }
                Column::Float(v) => {
                    column.typed::<DoubleType>().write_batch(&v, None, None)?;
                }
                Column::Bool(v) => {
                    column.typed::<BoolType>().write_batch(&v, None, None)?;
                }
                Column::Text(v) => {
                    let v: Vec<ByteArray> = v
                        .into_iter()
                        .map(|s| ByteArray::from(s.into_bytes()))
                        .collect();
                    column
                        .typed::<ByteArrayType>()
                        .write_batch(&v, None, None)?;
                }
                Column::OptionalText(v) => {
                    let defined: Vec<i16> = v.iter().map(|s| i16::from(s.is_some())).collect();
                    let values: Vec<ByteArray> = v
                        .into_iter()
                        .flatten()
                        .map(|s| ByteArray::from(s.into_bytes()))
                        .collect();
                    column
                        .typed::<ByteArrayType>()
                        .write_batch(&values, Some(&defined), None)?;
                }
            }
            column.close()?;
        }
        group.close()?;
        writer.close()?;
        Ok(())
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e.to_string());
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        e.to_string()
    })
}
