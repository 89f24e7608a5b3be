//! `apm certify` and `apm allocate`: the stability certificate
//! of a controller's shared compliance against a surface, and the
//! allocation of a tool-tip stiffness to `K_v` and the servo caps.

use crate::cli::control::{CliError, ControllerArgs};
use apm_sim::compliance::allocate::{allocate, Allocation, Target};
use apm_sim::compliance::verify::verification_plant;
use apm_sim::compliance::{certify_config, paper_config_of, Certificate, ComplianceError};
use std::io::Write;

/// `apm certify`.
#[derive(clap::Args, Debug, Clone)]
pub struct CertifyArgs {
    /// The controller, its configuration and arm.
    #[command(flatten)]
    pub controller: ControllerArgs,
    /// Surface stiffness k_c, N/m (the plant's default wall: 1000).
    #[arg(long, default_value_t = 1000.0)]
    pub contact_stiffness: f64,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `apm allocate`.
#[derive(clap::Args, Debug, Clone)]
pub struct AllocateArgs {
    /// Wanted tool-tip stiffness along the contact normal, N/m.
    #[arg(long)]
    pub tip_stiffness: f64,
    /// Largest base excursion under the push, m.
    #[arg(long)]
    pub max_base_excursion: f64,
    /// The push, N (default: the wall scenario's, tip stiffness × 0.2 m).
    #[arg(long)]
    pub force: Option<f64>,
    /// Surface stiffness the result is certified against, N/m.
    #[arg(long, default_value_t = 1000.0)]
    pub contact_stiffness: f64,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// A failed `certify` or `allocate`: bad input (2) or output (1).
#[derive(Debug, thiserror::Error)]
pub enum ComplianceCliError {
    /// The controller, its configuration or a figure.
    #[error("{0}")]
    Cli(#[from] CliError),
    /// The model or the target.
    #[error("{0}")]
    Compliance(#[from] ComplianceError),
    /// Writing stdout.
    #[error("stdout: {0}")]
    Io(#[from] std::io::Error),
}

impl ComplianceCliError {
    /// 1 for output failures, 2 for everything the input decides.
    pub fn exit_code(&self) -> u8 {
        match self {
            ComplianceCliError::Io(_) | ComplianceCliError::Cli(CliError::Io(_)) => 1,
            _ => 2,
        }
    }
}

/// `apm certify`: the certificate, as text or JSON.
pub fn certify(args: &CertifyArgs, out: &mut impl Write) -> Result<(), ComplianceCliError> {
    let (entry, options) = args.controller.resolve()?;
    crate::cli::control::warn_for(entry, &options);
    let config = paper_config_of(entry.name, &options)?;
    let cert = certify_config(
        entry.name,
        &config,
        &verification_plant(1),
        args.contact_stiffness,
    )?;
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&cert).unwrap_or_default())?;
    } else {
        print_certificate(&cert, out)?;
    }
    Ok(())
}

fn print_certificate(c: &Certificate, out: &mut impl Write) -> std::io::Result<()> {
    writeln!(out, "controller                 {}", c.controller)?;
    writeln!(
        out,
        "contact stiffness          {} N/m",
        c.contact_stiffness_n_per_m
    )?;
    writeln!(out, "stable                     {}", c.stable)?;
    writeln!(out, "spectral_radius            {:.6}", c.spectral_radius)?;
    writeln!(out, "min_damping_ratio          {:.4}", c.min_damping_ratio)?;
    if let Some(m) = &c.dominant_mode {
        writeln!(
            out,
            "dominant_mode              |mu| {:.6}, {:.3} Hz, damping {:.3}, {} channel, mostly '{}'",
            m.modulus, m.frequency_hz, m.damping_ratio, m.channel, m.state
        )?;
    }
    writeln!(
        out,
        "arm                        caps {} N·m, push {:.3} N, {} ({:.0} N/m at the tip)",
        c.torque_cap_nm,
        c.operating_force_n,
        if c.arm_holds { "holds" } else { "back-drives" },
        c.arm_stiffness_n_per_m
    )?;
    let ranges: Vec<String> = c
        .stable_contact_stiffness_n_per_m
        .iter()
        .map(|[a, b]| format!("[{a:.4e}, {b:.4e}]"))
        .collect();
    writeln!(
        out,
        "stable k_c in [10, 1e6]    {} N/m",
        if ranges.is_empty() {
            String::from("none")
        } else {
            ranges.join(" ")
        }
    )?;
    let t = &c.touch;
    writeln!(
        out,
        "wall touch (linear)        peak push {:.3} N, min push {:.3} N, {}",
        t.peak_push_n,
        t.min_push_n,
        match t.opens_at_s {
            Some(s) => format!("the contact opens {s:.2} s after touching (bounce)"),
            None => String::from("the contact stays closed"),
        }
    )
}

/// `apm allocate`: `K_v` and the caps, with the certificate.
pub fn allocate_cmd(args: &AllocateArgs, out: &mut impl Write) -> Result<(), ComplianceCliError> {
    let a = allocate(
        &Target {
            tip_stiffness_n_per_m: args.tip_stiffness,
            max_base_excursion_m: args.max_base_excursion,
            force_n: args.force,
            contact_stiffness_n_per_m: args.contact_stiffness,
        },
        &verification_plant(1),
    )?;
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&a).unwrap_or_default())?;
    } else {
        print_allocation(&a, out)?;
    }
    Ok(())
}

fn print_allocation(a: &Allocation, out: &mut impl Write) -> std::io::Result<()> {
    writeln!(out, "method                     {}", a.method)?;
    writeln!(out, "push                       {:.4} N", a.force_n)?;
    writeln!(
        out,
        "K_v                        {:.4} N/m",
        a.admittance_stiffness_n_per_m
    )?;
    writeln!(out, "servo torque caps          {:.4} N·m", a.torque_cap_nm)?;
    writeln!(
        out,
        "arm (holding)              {:.1} N/m, yields at {:.3} N",
        a.arm_stiffness_n_per_m, a.arm_yield_force_n
    )?;
    writeln!(
        out,
        "tip stiffness              {:.4} N/m",
        a.tip_stiffness_n_per_m
    )?;
    writeln!(
        out,
        "base excursion             {:.4} m",
        a.base_excursion_m
    )?;
    writeln!(out, "certificate:")?;
    print_certificate(&a.certificate, out)
}
