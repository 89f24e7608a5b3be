//! `apm soak`: its arguments ([`apm_sim::soak`] runs it).

use apm_sim::soak::{SoakPlan, DEFAULT_CONTROLLERS};

/// Arguments of `apm soak`.
#[derive(clap::Args, Debug, Clone)]
#[command(
    after_help = "Exit status: 0 when every check holds, 3 when one fails (the summary says which), \
                  2 on bad input, 1 when the simulation stops (controller error, divergence) or on I/O failure."
)]
pub struct SoakArgs {
    /// Simulated hours per controller (whole 60 s cycles, at least one).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub hours: f64,
    /// Seed of the plant's noise and of the cycles' draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The controllers, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_CONTROLLERS.iter().map(|s| s.to_string()))]
    pub controllers: Vec<String>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

impl From<&SoakArgs> for SoakPlan {
    fn from(a: &SoakArgs) -> Self {
        Self {
            hours: a.hours,
            seed: a.seed,
            controllers: a.controllers.clone(),
            json: a.json,
        }
    }
}
