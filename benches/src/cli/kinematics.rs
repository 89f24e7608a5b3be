//! `apm ik`, `apm fk`, `apm workspace` and `apm list`: the arm's kinematics
//! (paper section III-A-2/B, `shared/design/KINEMATICS.md`) from the command
//! line. `ik` and `fk` parse their flags into [`apm_sim::kinematics`]'s
//! typed queries and print the report; `workspace` sweeps and plots.
//! Numbers go to stdout, progress to stderr; bad input is an
//! [`KinCliError`] with exit status 2.

use apm_core::kinematics::workspace::{self, Grid, Sample};
use apm_core::kinematics::{ArmPose, Geometry, IkError, Preset, WorkspaceBox};
use apm_sim::kinematics::{self as query, geometry_json, KinematicsQueryError};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::report::plot::{self, HeatMapStyle, HeatPanel};

pub use apm_sim::experiment::{preset_section, ListSection};

/// Errors of the kinematics commands.
#[derive(Debug, thiserror::Error)]
pub enum KinCliError {
    /// Bad input of `apm workspace` (grid size out of bounds): exit
    /// status 2.
    #[error("{0}")]
    BadInput(String),
    /// An unknown preset, a non-finite number, an unreachable pose or
    /// servo angles without a pose: exit status 2.
    #[error("{0}")]
    Query(#[from] KinematicsQueryError),
    /// Writing output failed: exit status 1.
    #[error("{0}")]
    Io(String),
    /// A plot failed: exit status 1.
    #[error("{0}")]
    Plot(#[from] plot::PlotError),
}

impl KinCliError {
    /// The process exit status for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            KinCliError::BadInput(_) | KinCliError::Query(_) => 2,
            KinCliError::Io(_) | KinCliError::Plot(_) => 1,
        }
    }
}

fn io_err(path: &Path, e: std::io::Error) -> KinCliError {
    KinCliError::Io(format!("{}: {e}", path.display()))
}

/// The geometry preset option shared by the kinematics commands.
#[derive(clap::Args, Debug, Clone)]
pub struct PresetArg {
    /// Link set: default | authors (see `apm list`).
    #[arg(long, default_value = "default")]
    pub preset: String,
}

impl PresetArg {
    /// The preset and its geometry.
    pub fn resolve(&self) -> Result<(Preset, Geometry<f64>), KinCliError> {
        let preset = query::parse_preset(&self.preset)?;
        Ok((preset, Geometry::preset(preset)))
    }
}

/// `apm ik`: servo angles for a pose.
#[derive(clap::Args, Debug, Clone)]
pub struct IkArgs {
    /// Extension z_e, m.
    #[arg(long = "z-e", allow_negative_numbers = true)]
    pub z_e: f64,
    /// Rotation θ_e about y, rad.
    #[arg(long = "theta-e", allow_negative_numbers = true)]
    pub theta_e: f64,
    /// Rotation ψ_e about x, rad.
    #[arg(long = "psi-e", allow_negative_numbers = true)]
    pub psi_e: f64,
    /// The geometry preset.
    #[command(flatten)]
    pub preset: PresetArg,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `apm fk`: the pose for servo angles.
#[derive(clap::Args, Debug, Clone)]
pub struct FkArgs {
    /// Servo 1 angle Θ_1, rad.
    #[arg(long, allow_negative_numbers = true)]
    pub theta1: f64,
    /// Servo 2 angle Θ_2, rad.
    #[arg(long, allow_negative_numbers = true)]
    pub theta2: f64,
    /// Servo 3 angle Θ_3, rad.
    #[arg(long, allow_negative_numbers = true)]
    pub theta3: f64,
    /// The geometry preset.
    #[command(flatten)]
    pub preset: PresetArg,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `apm workspace`: the reachable grid of the paper's box.
#[derive(clap::Args, Debug, Clone)]
pub struct WorkspaceArgs {
    /// The geometry preset.
    #[command(flatten)]
    pub preset: PresetArg,
    /// Output directory (created).
    #[arg(long, default_value = "report/workspace")]
    pub out: PathBuf,
    /// Grid points per axis (n³ poses), 2..=200.
    #[arg(long, default_value_t = 41)]
    pub n: usize,
}

fn geometry_line(preset: Preset, g: &Geometry<f64>) -> String {
    format!(
        "{}: r {} b {} l {} L {} m, servos [{:.4}, {:.4}] rad",
        preset.name(),
        g.r(),
        g.b(),
        g.l(),
        g.big_l(),
        g.config().servo_min_rad,
        g.config().servo_max_rad
    )
}

/// `apm ik`'s query: [`query::ik`] of its pose for its preset.
pub fn ik_report(args: &IkArgs) -> Result<query::IkReport, KinCliError> {
    let preset = query::parse_preset(&args.preset.preset)?;
    let pose = ArmPose::new(args.z_e, args.theta_e, args.psi_e);
    Ok(query::ik(pose, preset)?)
}

/// `apm fk`'s query: [`query::fk`] of its servo angles for its preset.
pub fn fk_report(args: &FkArgs) -> Result<query::FkReport, KinCliError> {
    let preset = query::parse_preset(&args.preset.preset)?;
    Ok(query::fk([args.theta1, args.theta2, args.theta3], preset)?)
}

/// `apm ik`: prints Θ_1..3 (rad), x_e and the geometry; `--json` prints one
/// object `{preset, pose, servo_angles_rad, servo_angles_deg, x_e,
/// condition, geometry: {r, b, l, L, ...}}` ([`query::IkReport::to_json`]).
pub fn ik(args: &IkArgs, out: &mut impl Write) -> Result<(), KinCliError> {
    let w = |e: std::io::Error| KinCliError::Io(format!("stdout: {e}"));
    let report = ik_report(args)?;
    if args.json {
        return writeln!(out, "{}", report.to_json()).map_err(w);
    }
    let ik = report.solution;
    let deg = ik.servo_angles_rad.map(f64::to_degrees);
    let [a, b, c] = ik.servo_angles_rad;
    writeln!(out, "servo_angles_rad  {a:.12} {b:.12} {c:.12}").map_err(w)?;
    writeln!(
        out,
        "servo_angles_deg  {:.6} {:.6} {:.6}",
        deg[0], deg[1], deg[2]
    )
    .map_err(w)?;
    // (+ 0.0 prints -0.0 as 0.)
    writeln!(out, "x_e_m             {:.12}", ik.x_e + 0.0).map_err(w)?;
    if let Some(k) = report.condition {
        writeln!(out, "condition         {k:.4}").map_err(w)?;
    }
    writeln!(
        out,
        "geometry          {}",
        geometry_line(report.preset, &report.geometry)
    )
    .map_err(w)?;
    Ok(())
}

/// `apm fk`: prints z_e, θ_e, ψ_e, x_e (Newton from the workspace centre);
/// `--json` prints one object with those, the iterations and the residual
/// ([`query::FkReport::to_json`]).
pub fn fk(args: &FkArgs, out: &mut impl Write) -> Result<(), KinCliError> {
    let w = |e: std::io::Error| KinCliError::Io(format!("stdout: {e}"));
    let report = fk_report(args)?;
    if args.json {
        return writeln!(out, "{}", report.to_json()).map_err(w);
    }
    let s = report.solution;
    let p = s.pose;
    writeln!(out, "z_e_m        {:.12}", p.z_e).map_err(w)?;
    writeln!(out, "theta_e_rad  {:.12}", p.theta_e + 0.0).map_err(w)?;
    writeln!(out, "psi_e_rad    {:.12}", p.psi_e + 0.0).map_err(w)?;
    writeln!(out, "x_e_m        {:.12}", s.x_e + 0.0).map_err(w)?;
    writeln!(
        out,
        "iterations   {} (residual {:.2e} m)",
        s.iterations, s.residual_m
    )
    .map_err(w)?;
    writeln!(
        out,
        "geometry     {}",
        geometry_line(report.preset, &report.geometry)
    )
    .map_err(w)?;
    Ok(())
}

/// A step that may take over a second: [`crate::progress::Bar`] while it
/// runs, then one line with the elapsed time.
struct Progress {
    label: String,
    start: Instant,
    bar: crate::progress::Bar,
}

impl Progress {
    fn new(label: impl Into<String>, total: usize) -> Self {
        let label = label.into();
        Self {
            bar: crate::progress::Bar::new(total, &label),
            label,
            start: Instant::now(),
        }
    }

    fn tick(&mut self, done: usize) {
        self.bar.set(done);
    }

    fn finish(self, detail: &str) {
        self.bar.finish();
        let dt = self.start.elapsed().as_secs_f64();
        eprintln!("{}: {dt:.2} s {detail}", self.label);
    }
}

/// Column names of the workspace CSV.
pub const CSV_HEADER: &str = "z_e,theta_e,psi_e,reachable,failure,leg,theta1,theta2,theta3,servo_margin_rad,unit_force_torque_nm,det_sign,condition";

fn failure_name(e: &IkError<f64>) -> &'static str {
    match e {
        IkError::NonFinite { .. } => "non_finite",
        IkError::NoRealRoot { .. } => "no_real_root",
        IkError::OutOfRange { .. } => "out_of_range",
        IkError::Ambiguous { .. } => "ambiguous",
        IkError::Degenerate { .. } => "degenerate",
        _ => "other",
    }
}

/// One CSV row (no newline) for a sample; empty fields where a value does
/// not exist.
pub fn csv_row(s: &Sample<f64>) -> String {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.9e}")).unwrap_or_default();
    let angles = match s.servo_angles_rad {
        Some([a, b, c]) => format!("{a:.12},{b:.12},{c:.12}"),
        None => ",,".to_string(),
    };
    let (failure, leg) = match &s.failure {
        Some(e) => (
            failure_name(e),
            e.leg().map(|l| l.number().to_string()).unwrap_or_default(),
        ),
        None => ("", String::new()),
    };
    format!(
        "{:.9},{:.9},{:.9},{},{},{},{},{},{},{},{}",
        s.pose.z_e,
        s.pose.theta_e,
        s.pose.psi_e,
        u8::from(s.reachable),
        failure,
        leg,
        angles,
        opt(s.servo_margin_rad),
        opt(s.unit_force_torque_nm),
        s.det_sign,
        opt(s.condition),
    )
}

/// `apm workspace`: sweeps an n³ grid of the paper's box, writes
/// `workspace.csv`, `summary.json`, `reachable_slices.png` (servo margin of
/// the reachable (θ_e, ψ_e) cells at six z_e), `condition_slices.png` and
/// `reachable_fraction.png`, and prints the figures (paper fig. 4).
pub fn workspace(args: &WorkspaceArgs, out: &mut impl Write) -> Result<(), KinCliError> {
    let (preset, g) = args.preset.resolve()?;
    if !(2..=200).contains(&args.n) {
        return Err(KinCliError::BadInput(format!(
            "--n must be in 2..=200, got {}",
            args.n
        )));
    }
    run_workspace(preset.name(), &g, args.n, &args.out, out)
}

/// The body of `apm workspace` for any geometry (the tests run it on
/// KINEMATICS.md's singularity-crossing geometry).
pub fn run_workspace(
    name: &str,
    g: &Geometry<f64>,
    n: usize,
    dir: &Path,
    out: &mut impl Write,
) -> Result<(), KinCliError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let grid = Grid::cube(n, WorkspaceBox::paper());
    let total = grid.points();

    let mut progress = Progress::new(format!("workspace {name}: sweep of {total} poses"), total);
    let mut samples: Vec<Sample<f64>> = Vec::with_capacity(total);
    workspace::sweep(g, &grid, |s| {
        samples.push(*s);
        if samples.len().is_multiple_of(65536) {
            progress.tick(samples.len());
        }
    });
    // The sweep visits θ_e, ψ_e, z_e (outer to inner); sort to z-major.
    samples.sort_by_key(|s| (s.index[0], s.index[1], s.index[2]));
    progress.finish("");
    let summary = workspace::analyse(g, &grid);

    let csv_path = dir.join("workspace.csv");
    let mut progress = Progress::new(format!("workspace {name}: {}", csv_path.display()), total);
    {
        let file = std::fs::File::create(&csv_path).map_err(|e| io_err(&csv_path, e))?;
        let mut w = std::io::BufWriter::new(file);
        writeln!(w, "{CSV_HEADER}").map_err(|e| io_err(&csv_path, e))?;
        for (k, s) in samples.iter().enumerate() {
            writeln!(w, "{}", csv_row(s)).map_err(|e| io_err(&csv_path, e))?;
            if k % 65536 == 0 {
                progress.tick(k);
            }
        }
        w.flush().map_err(|e| io_err(&csv_path, e))?;
    }
    progress.finish(&format!("({total} rows)"));

    let summary_path = dir.join("summary.json");
    let summary_json = json!({
        "preset": name,
        "geometry": geometry_json(g),
        "grid": {"n": n, "z_e": [grid.bounds.z_min, grid.bounds.z_max], "tilt_max_rad": grid.bounds.tilt_max},
        "summary": summary,
    });
    std::fs::write(&summary_path, format!("{summary_json:#}\n"))
        .map_err(|e| io_err(&summary_path, e))?;

    let mut progress = Progress::new(format!("workspace {name}: plots"), 2);
    plot_slices(name, g, &grid, &samples, dir)?;
    progress.tick(1);
    let fractions: Vec<(f64, f64)> = (0..grid.nz)
        .map(|k| {
            let slice = &samples[k * grid.ntheta * grid.npsi..(k + 1) * grid.ntheta * grid.npsi];
            let r = slice.iter().filter(|s| s.reachable).count();
            (grid.z_at(k), r as f64 / slice.len() as f64)
        })
        .collect();
    plot::line_chart(
        &dir.join("reachable_fraction.png"),
        &format!("{name}: reachable fraction of each (θ_e, ψ_e) slice, |θ_e|, |ψ_e| ≤ π/4"),
        "z_e (m)",
        "reachable fraction",
        &[("reachable", &fractions)],
    )?;
    progress.finish(&format!("({})", dir.display()));

    let w = |e: std::io::Error| KinCliError::Io(format!("stdout: {e}"));
    let opt = |v: Option<f64>, prec: usize| {
        v.map(|x| format!("{x:.prec$}"))
            .unwrap_or_else(|| "-".into())
    };
    writeln!(
        out,
        "geometry              {}",
        geometry_line_named(name, g)
    )
    .map_err(w)?;
    writeln!(
        out,
        "grid                  {n}^3 = {total} poses, z_e 0.13..0.22 m, |θ_e|, |ψ_e| <= π/4"
    )
    .map_err(w)?;
    writeln!(
        out,
        "reachable_fraction    {:.6} ({} poses)",
        summary.reachable_fraction, summary.reachable
    )
    .map_err(w)?;
    writeln!(
        out,
        "det_gx_sign           negative {} positive {} zero {}",
        summary.det_sign_negative, summary.det_sign_positive, summary.det_sign_zero
    )
    .map_err(w)?;
    writeln!(out, "crosses_singularity   {}", summary.crosses_singularity).map_err(w)?;
    writeln!(out, "ambiguous             {}", summary.ambiguous).map_err(w)?;
    writeln!(
        out,
        "max_condition         {}",
        opt(summary.max_condition, 3)
    )
    .map_err(w)?;
    writeln!(
        out,
        "min_servo_margin_rad  {}",
        opt(summary.min_servo_margin, 5)
    )
    .map_err(w)?;
    writeln!(
        out,
        "max_torque_per_n_nm   {}",
        opt(summary.max_unit_force_torque_nm, 5)
    )
    .map_err(w)?;
    writeln!(out, "output                {}", dir.display()).map_err(w)?;
    Ok(())
}

fn geometry_line_named(name: &str, g: &Geometry<f64>) -> String {
    match Preset::from_name(name) {
        Some(p) => geometry_line(p, g),
        None => format!(
            "{name}: r {} b {} l {} L {} m",
            g.r(),
            g.b(),
            g.l(),
            g.big_l()
        ),
    }
}

/// Six z_e slices of the (θ_e, ψ_e) plane: servo margin of the reachable
/// cells, and the condition number where every leg closes.
fn plot_slices(
    name: &str,
    _g: &Geometry<f64>,
    grid: &Grid<f64>,
    samples: &[Sample<f64>],
    dir: &Path,
) -> Result<(), KinCliError> {
    let per_slice = grid.ntheta * grid.npsi;
    let count = grid.nz.min(6);
    let picks: Vec<usize> = (0..count)
        .map(|k| {
            if count > 1 {
                k * (grid.nz - 1) / (count - 1)
            } else {
                0
            }
        })
        .collect();
    // Cells: x = θ_e (index j), y = ψ_e (index i); samples are z, θ, ψ-major.
    let cells = |k: usize, f: &dyn Fn(&Sample<f64>) -> Option<f64>| -> Vec<Option<f64>> {
        let slice = &samples[k * per_slice..(k + 1) * per_slice];
        let mut v = vec![None; per_slice];
        for s in slice {
            v[s.index[2] * grid.ntheta + s.index[1]] = f(s);
        }
        v
    };
    let margins: Vec<Vec<Option<f64>>> = picks
        .iter()
        .map(|&k| {
            cells(k, &|s| {
                if s.reachable {
                    s.servo_margin_rad
                } else {
                    None
                }
            })
        })
        .collect();
    let conditions: Vec<Vec<Option<f64>>> = picks
        .iter()
        .map(|&k| cells(k, &|s| if s.reachable { s.condition } else { None }))
        .collect();
    let titles: Vec<String> = picks
        .iter()
        .map(|&k| format!("z_e = {:.3} m", grid.z_at(k)))
        .collect();
    let t = grid.bounds.tilt_max;
    let style = HeatMapStyle {
        title: "",
        x_label: "θ_e (rad)",
        y_label: "ψ_e (rad)",
        x_range: (-t, t),
        y_range: (-t, t),
        colour_label: "servo margin (rad)",
        colour_range: None,
        log_colour: false,
        columns: 3,
        ..HeatMapStyle::default()
    };
    fn panels<'a>(
        values: &'a [Vec<Option<f64>>],
        titles: &'a [String],
        nx: usize,
        ny: usize,
    ) -> Vec<HeatPanel<'a>> {
        values
            .iter()
            .zip(titles)
            .map(|(v, t)| HeatPanel {
                title: t,
                values: v,
                nx,
                ny,
            })
            .collect()
    }
    let (nx, ny) = (grid.ntheta, grid.npsi);
    let title = format!("{name}: reachable poses (grey: unreachable), servo margin to [-π/2, π/2]");
    plot::heat_maps(
        &dir.join("reachable_slices.png"),
        &HeatMapStyle {
            title: &title,
            ..style.clone()
        },
        &panels(&margins, &titles, nx, ny),
    )?;
    let title = format!("{name}: scaled condition number of G_x (grey: unreachable)");
    plot::heat_maps(
        &dir.join("condition_slices.png"),
        &HeatMapStyle {
            title: &title,
            colour_label: "condition",
            log_colour: true,
            ..style
        },
        &panels(&conditions, &titles, nx, ny),
    )?;
    Ok(())
}

/// `apm list`: prints each section's heading and its `name  description`
/// lines. Other commands add their sections (scenarios, controllers).
pub fn list(sections: &[ListSection], out: &mut impl Write) -> std::io::Result<()> {
    for (k, section) in sections.iter().enumerate() {
        if k > 0 {
            writeln!(out)?;
        }
        writeln!(out, "{}:", section.title)?;
        let width = section
            .items
            .iter()
            .map(|(n, _)| n.len())
            .max()
            .unwrap_or(0);
        for (name, description) in &section.items {
            writeln!(out, "  {name:width$}  {description}")?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ik_args(z: f64, t: f64, p: f64, json: bool) -> IkArgs {
        IkArgs {
            z_e: z,
            theta_e: t,
            psi_e: p,
            preset: PresetArg {
                preset: "default".into(),
            },
            json,
        }
    }

    #[test]
    fn ik_json_has_the_documented_fields() {
        let mut out = Vec::new();
        ik(&ik_args(0.175, 0.0, 0.0, true), &mut out).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        let angles = v["servo_angles_rad"].as_array().unwrap();
        assert_eq!(angles.len(), 3);
        assert!((angles[0].as_f64().unwrap() - 0.074_718_737_866_221_75).abs() < 1e-15);
        assert_eq!(v["x_e"].as_f64(), Some(0.0));
        assert_eq!(v["geometry"]["L"].as_f64(), Some(0.18));
        assert_eq!(v["geometry"]["r"].as_f64(), Some(0.04));
    }

    #[test]
    fn unreachable_and_bad_input_exit_2() {
        let e = ik(&ik_args(0.5, 0.0, 0.0, false), &mut Vec::new()).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("leg 1"), "{e}");
        let e = ik(&ik_args(f64::NAN, 0.0, 0.0, false), &mut Vec::new()).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let bad = IkArgs {
            preset: PresetArg {
                preset: "nope".into(),
            },
            ..ik_args(0.17, 0.0, 0.0, false)
        };
        let e = ik(&bad, &mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("default, authors"), "{e}");
    }

    #[test]
    fn workspace_reports_the_crossing_geometry_as_crossing() {
        let dir =
            std::env::temp_dir().join(format!("apm-workspace-crossing-{}", std::process::id()));
        let crossing =
            Geometry::new(apm_core::kinematics::GeometryConfig::singularity_crossing()).unwrap();
        let mut out = Vec::new();
        run_workspace("crossing", &crossing, 9, &dir, &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("crosses_singularity   true"), "{text}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["geometry"]["b"].as_f64(), Some(0.05));
        assert!(summary["summary"]["det_sign_positive"].as_u64().unwrap() > 0);
        assert!(summary["summary"]["det_sign_negative"].as_u64().unwrap() > 0);
        // 9^3 rows and the header.
        let rows = std::fs::read_to_string(dir.join("workspace.csv"))
            .unwrap()
            .lines()
            .count();
        assert_eq!(rows, 9 * 9 * 9 + 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn fk_inverts_ik() {
        let g = Geometry::<f64>::preset(Preset::Default);
        let pose = ArmPose::new(0.19, 0.3, -0.4);
        let a = g.inverse(&pose).unwrap().servo_angles_rad;
        let args = FkArgs {
            theta1: a[0],
            theta2: a[1],
            theta3: a[2],
            preset: PresetArg {
                preset: "default".into(),
            },
            json: true,
        };
        let mut out = Vec::new();
        fk(&args, &mut out).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        for (k, want) in [("z_e", 0.19), ("theta_e", 0.3), ("psi_e", -0.4)] {
            assert!((v[k].as_f64().unwrap() - want).abs() < 1e-12, "{k}");
        }
        assert!((v["x_e"].as_f64().unwrap() - g.parasitic_x(&pose)).abs() < 1e-15);
    }

    #[test]
    fn csv_rows_match_the_header() {
        let g = Geometry::<f64>::preset(Preset::Default);
        let cols = CSV_HEADER.split(',').count();
        for pose in [ArmPose::workspace_centre(), ArmPose::new(0.5, 0.0, 0.0)] {
            let row = csv_row(&workspace::sample(&g, &pose));
            assert_eq!(row.split(',').count(), cols, "{row}");
        }
    }

    #[test]
    fn list_prints_presets() {
        let mut out = Vec::new();
        list(&[preset_section()], &mut out).unwrap();
        let s = String::from_utf8(out).unwrap();
        assert!(
            s.starts_with("presets:\n  default  ") && s.contains("\n  authors  "),
            "{s}"
        );
    }
}
