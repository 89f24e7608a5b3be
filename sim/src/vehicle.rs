//! `--vehicle NAME|FILE` (and Python's `vehicle=`): a preset's name or a
//! TOML file holding a [`VehicleDescription`], checked before anything
//! runs.

use apm_core::vehicle::{Vehicle, VehicleDescription, VehicleError};
use std::path::{Path, PathBuf};

/// Why a `--vehicle` argument gave no description. Each names the file
/// (or the name) and what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum VehicleArgError {
    /// Neither a preset's name nor a readable file.
    #[error(
        "--vehicle {name}: no preset of that name (known: {known}) and no such file ({source})"
    )]
    Unknown {
        /// The argument.
        name: String,
        /// The presets.
        known: String,
        /// Why the file could not be read.
        source: std::io::Error,
    },
    /// The file is not a vehicle description.
    #[error("{error}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The TOML error: it names the file, the line and column, and the
        /// key.
        error: Box<crate::config_text::ConfigError>,
    },
    /// The description parses but a figure is wrong: `FILE:LINE:COLUMN:`
    /// of the key that sets it, where the file sets it on a line of its own.
    #[error("{}{}: {error}", path.display(), Position(*at))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The 1-based line and column of the key at fault.
        at: Option<(usize, usize)>,
        /// The field and its value.
        error: VehicleError<f64>,
    },
}

/// `:LINE:COLUMN`, or nothing.
struct Position(Option<(usize, usize)>);

impl std::fmt::Display for Position {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some((line, column)) => write!(f, ":{line}:{column}"),
            None => Ok(()),
        }
    }
}

/// The presets' names, comma-separated.
pub fn preset_names() -> String {
    Vehicle::ALL.map(Vehicle::name).join(", ")
}

/// The description `arg` names: a preset ([`Vehicle::name`]) or a TOML file
/// ([`parse`]).
pub fn resolve(arg: &str) -> Result<VehicleDescription<f64>, VehicleArgError> {
    if let Some(v) = Vehicle::from_name(arg) {
        return Ok(v.description());
    }
    let path = Path::new(arg);
    let text = std::fs::read_to_string(path).map_err(|source| VehicleArgError::Unknown {
        name: arg.to_string(),
        known: preset_names(),
        source,
    })?;
    parse(&text, path)
}

/// A description from TOML text (`path` names it in errors), validated.
pub fn parse(text: &str, path: &Path) -> Result<VehicleDescription<f64>, VehicleArgError> {
    let reference = Vehicle::Paper.description::<f64>();
    let file = path.display().to_string();
    let d: VehicleDescription<f64> = crate::config_text::parse(text, Some(&file), &reference)
        .map_err(|error| VehicleArgError::Parse {
            path: path.to_path_buf(),
            error,
        })?;
    d.validate().map_err(|error| VehicleArgError::Invalid {
        path: path.to_path_buf(),
        at: crate::config_text::key_position(
            text,
            &[],
            // `inertia_kg_m2[2]`: the array's key.
            error.field().split('[').next().unwrap_or_default(),
        ),
        error,
    })?;
    Ok(d)
}

/// A description that is already a table (Python's `vehicle=` dict),
/// read with no text in between ([`crate::config_text::from_table`]) and
/// validated; `name` (`vehicle=`) names it in errors, which have no line.
pub fn from_table(
    table: toml::Table,
    name: &str,
) -> Result<VehicleDescription<f64>, VehicleArgError> {
    let reference = Vehicle::Paper.description::<f64>();
    let path = Path::new(name);
    let d: VehicleDescription<f64> =
        crate::config_text::from_table(table, &reference).map_err(|mut error| {
            error.file = Some(name.to_string());
            VehicleArgError::Parse {
                path: path.to_path_buf(),
                error,
            }
        })?;
    d.validate().map_err(|error| VehicleArgError::Invalid {
        path: path.to_path_buf(),
        at: None,
        error,
    })?;
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_resolve_by_name_and_files_by_path() {
        assert_eq!(resolve("px4-sih").unwrap().mass_kg, 1.0);
        let dir = std::env::temp_dir().join(format!("apm-vehicle-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("mine.toml");
        let mut d = Vehicle::Px4Sih.description::<f64>();
        d.mass_kg = 1.2;
        std::fs::write(&file, toml::to_string(&d).unwrap()).unwrap();
        assert_eq!(resolve(file.to_str().unwrap()).unwrap(), d);
        // A misspelt key names itself; a bad figure names the field.
        let text = toml::to_string(&d).unwrap().replace("mass_kg", "mass");
        std::fs::write(&file, &text).unwrap();
        let e = resolve(file.to_str().unwrap()).unwrap_err().to_string();
        let line = text.lines().position(|l| l.starts_with("mass =")).unwrap() + 1;
        assert!(
            e.starts_with(&format!(
                "{}:{line}:1: unknown field `mass` at the top level; did you mean `mass_kg`?",
                file.display()
            )),
            "{e}"
        );
        // A wrong type: the column is the value's.
        let text = toml::to_string(&d)
            .unwrap()
            .replace("mass_kg = 1.2", "mass_kg = \"heavy\"");
        std::fs::write(&file, &text).unwrap();
        let e = resolve(file.to_str().unwrap()).unwrap_err().to_string();
        let line = text.lines().position(|l| l.starts_with("mass_kg")).unwrap() + 1;
        assert!(
            e.starts_with(&format!("{}:{line}:11: invalid type", file.display())),
            "{e}"
        );
        // A figure the vehicle cannot fly: the line of its key, indented
        // under a comment here.
        d.max_thrust_per_rotor_n = 2.0;
        let text = toml::to_string(&d).unwrap().replace(
            "max_thrust_per_rotor_n",
            "# too weak\n  max_thrust_per_rotor_n",
        );
        std::fs::write(&file, &text).unwrap();
        let e = resolve(file.to_str().unwrap()).unwrap_err().to_string();
        let line = text
            .lines()
            .position(|l| l.trim_start().starts_with("max_thrust_per_rotor_n"))
            .unwrap()
            + 1;
        assert!(
            e.starts_with(&format!("{}:{line}:3: ", file.display())),
            "{e}"
        );
        assert!(e.contains("cannot hover") && e.contains("8 N"), "{e}");
        let e = resolve("no-such-vehicle").unwrap_err().to_string();
        assert!(
            e.contains("known: paper, hummingbird, crazyflie, px4-sih"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
