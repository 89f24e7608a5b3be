//! The simulator side of the certificate and the allocation: the `wall`
//! scenario flown against a surface of a chosen stiffness, through one
//! helper ([`wall_run`]) so that the plant every check runs on is set in
//! one place.

use crate::registry::BoxedController;
use crate::run::{mean_over, paper_plant, simulate, Run, SimError};
use crate::scenarios::wall::{self, approach_setpoint};
use apm_core::kinematics::ArmPose;
use apm_plant::contact::Plane;
use apm_plant::realism::Realism;
use apm_plant::{Plant, PlantConfig};
use nalgebra::Vector3;

/// The plant every verification run flies: the scenarios' own
/// ([`paper_plant`], seed `seed`) with [`Realism::Ideal`] pinned. The
/// certificate's linear model has none of the lab's disturbances
/// (`--realism lab`: thrust mismatch, airflow, vibration, backlash), so it
/// is checked against the plant it models; the lab would blur the touch
/// boundary by its thrust spread.
pub fn verification_plant(seed: u64) -> PlantConfig<f64> {
    paper_plant(seed).with_realism(Realism::Ideal)
}

/// What a verification run measured over the `wall` contact window
/// ([`wall::CONTACT`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WallFigures {
    /// Share of steps with the tip on the wall.
    pub contact_fraction: f64,
    /// Peak-to-peak base x, m.
    pub x_peak_to_peak_m: f64,
    /// Mean force on the tip along the normal (pushing), N.
    pub mean_push_n: f64,
    /// Mean of `x_d − x` (the base held back by the wall), m.
    pub base_excursion_m: f64,
    /// Tool-tip stiffness along the normal: the mean push over the mean
    /// distance the tip is held short of where the setpoint would put it
    /// (`x_d + d_x`, the arm at its default pose), N/m.
    pub tip_stiffness_n_per_m: f64,
    /// How long after the first touch the tip first left the wall again,
    /// s, looking [`TOUCH_WINDOW_S`] ahead (`None`: it stayed on): the
    /// simulator's side of [`super::certify::Touch::opens_at_s`].
    pub touch_opens_after_s: Option<f64>,
    /// Whether the run crashed.
    pub crashed: bool,
}

/// How long after the first touch [`WallFigures::touch_opens_after_s`]
/// looks for the contact opening, s.
pub const TOUCH_WINDOW_S: f64 = 2.0;

/// The first loss of contact within [`TOUCH_WINDOW_S`] of the first touch.
fn touch_opens_after(records: &[apm_plant::StepRecord<f64>]) -> Option<f64> {
    let first = records.iter().position(|r| r.in_contact)?;
    let t0 = records[first].time_s;
    records[first..]
        .iter()
        .take_while(|r| r.time_s <= t0 + TOUCH_WINDOW_S)
        .find(|r| !r.in_contact)
        .map(|r| r.time_s - t0)
}

/// The `wall` scenario (hover, approach, push [`wall::BEHIND_M`] behind
/// the touching point) with `controller` against a wall of stiffness `k_c`
/// and damping `c_c`, on [`verification_plant`].
pub fn wall_run(
    controller: &mut BoxedController,
    k_c: f64,
    c_c: f64,
    seed: u64,
) -> Result<(Run, WallFigures), SimError> {
    let p0 = Vector3::from(wall::HOVER);
    let mut plant = Plant::new(verification_plant(seed)).map_err(SimError::Plant)?;
    plant
        .reset_hover(p0, 0.0, &ArmPose::workspace_centre())
        .map_err(SimError::Plant)?;
    let tip = plant.tip_world();
    let lever_x = tip.x - p0.x;
    let mut plane = Plane::vertical_wall(tip.x + wall::GAP_M, tip.y, 0.0)
        .ok_or_else(|| SimError::Build(String::from("wall geometry is not finite")))?;
    plane.stiffness = k_c;
    plane.damping = c_c;
    plant.add_plane(plane).map_err(SimError::Plant)?;
    let x_touch = p0.x + wall::GAP_M;
    let x_final = x_touch + wall::BEHIND_M;
    let run = simulate(
        controller.as_mut(),
        plant,
        100.0,
        wall::DURATION_S,
        |t| approach_setpoint(x_touch, x_final, t),
        |_, _| {},
    )?;
    let (a, b) = wall::CONTACT;
    let r = &run.records;
    let window = r
        .iter()
        .filter(|s| s.time_s >= a && s.time_s < b)
        .map(|s| s.truth.position_world.x);
    let (lo, hi) = window.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
        (l.min(x), h.max(x))
    });
    let push = mean_over(r, a, b, |s| -s.tip_force_world.x);
    let tip_x = mean_over(r, a, b, |s| s.tip_world.x);
    let figures = WallFigures {
        contact_fraction: mean_over(r, a, b, |s| if s.in_contact { 1.0 } else { 0.0 }),
        x_peak_to_peak_m: hi - lo,
        mean_push_n: push,
        base_excursion_m: mean_over(r, a, b, |s| {
            s.setpoint.position_world.x - s.truth.position_world.x
        }),
        tip_stiffness_n_per_m: push / (x_final + lever_x - tip_x),
        touch_opens_after_s: touch_opens_after(r),
        crashed: run.crash.is_some(),
    };
    Ok((run, figures))
}
