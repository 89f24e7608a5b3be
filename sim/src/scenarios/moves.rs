//! `moves` (the flight envelope; the paper flies none of these): large
//! setpoint steps that every controller must survive.
//!
//! | move | start → goal | what it exercises |
//! | --- | --- | --- |
//! | `descend-3m`, `descend-5m`, `descend-10m` | (0, 0, 1 + d) → (0, 0, 1) m | a downward demand far below hover: the thrust saturation's vertical priority (`apm_core::laws::decomposition`) |
//! | `climb-3m` | (0, 0, 1) → (0, 0, 4) m | the magnitude limit |
//! | `lateral-3m`, `lateral-5m` | (0, 0, 2) → (d, 0, 2) m | the tilt limit |
//! | `diagonal` | (0, 0, 4) → (2, 2, 1) m | all three at once |
//! | `yaw-180` | yaw 0 → π in place at (0, 0, 2) m | the attitude loop alone |
//! | `stop-5mps` | at (0, 0, 2) m moving at 5 m/s along x, hold there | braking |
//!
//! Every move starts level, 1 cm off the start point in y (at rest but for
//! `stop-5mps`), steps its setpoint to the goal at t = 0 and runs 30 s, in
//! an outdoor arena (60 m × 60 m, ground at 0, ceiling at 40 m: leaving it
//! is a crash, so a fly-away ends the run and the table says so).
//!
//! Metrics: `final_error_m` (mean position error over the last 2 s),
//! `overshoot_m` (highest z above the higher of start and goal),
//! `settling_time_s` (from which the position error stays within 0.1 m and,
//! for `yaw-180`, the yaw error within 0.05 rad; NaN if never),
//! `peak_tilt_rad`, `min_height_m`, and the crash with its cause.
//!
//! Without `--move`, `apm scenario moves` flies all nine and reports the
//! worst of each metric; `apm reproduce` runs each move as a variant.

use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::Entry;
use crate::run::{max_over, mean_over, simulate, tilt_rad, true_rpy, Run};
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_core::rotation::wrap_pi;
use apm_plant::Plant;
use nalgebra::Vector3;

/// Scenario name.
pub const NAME: &str = "moves";
/// One line.
pub const SUMMARY: &str = "flight envelope: descend 3/5/10 m, climb 3 m, lateral 3/5 m, diagonal, \
                           yaw 180° and a stop from 5 m/s, from rest 1 cm off (every controller must survive each)";
/// Run length, s.
pub const DURATION_S: f64 = 30.0;
/// The settling band on position, m.
pub const SETTLE_M: f64 = 0.1;
/// The settling band on yaw, rad.
pub const SETTLE_YAW_RAD: f64 = 0.05;
/// Lower corner of the outdoor arena, world, m.
pub const ARENA_MIN_M: [f64; 3] = [-30.0, -30.0, 0.0];
/// Upper corner of the outdoor arena, world, m.
pub const ARENA_MAX_M: [f64; 3] = [30.0, 30.0, 40.0];
/// The offset every move starts from, m (the 1 cm to the side).
pub const START_OFFSET_M: [f64; 3] = [0.0, 0.01, 0.0];

/// No figure of the paper.
pub const PAPER: &[(&str, &str)] = &[];

/// Report columns.
pub const REPORT: &[&str] = &[
    "final_error_m",
    "overshoot_m",
    "settling_time_s",
    "peak_tilt_rad",
    "min_height_m",
];

/// One move of the family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Move {
    /// 3 m down.
    Descend3,
    /// 5 m down.
    Descend5,
    /// 10 m down.
    Descend10,
    /// 3 m up.
    Climb3,
    /// 3 m along x.
    Lateral3,
    /// 5 m along x.
    Lateral5,
    /// 3 m down, 2 m along x and y each.
    Diagonal,
    /// Yaw 0 to π in place.
    Yaw180,
    /// From 5 m/s along x to a hold at the start.
    Stop5,
}

impl Move {
    /// Every move, in table order.
    pub const ALL: [Move; 9] = [
        Move::Descend3,
        Move::Descend5,
        Move::Descend10,
        Move::Climb3,
        Move::Lateral3,
        Move::Lateral5,
        Move::Diagonal,
        Move::Yaw180,
        Move::Stop5,
    ];

    /// Stable name (`--move`, file names).
    pub fn as_str(self) -> &'static str {
        match self {
            Move::Descend3 => "descend-3m",
            Move::Descend5 => "descend-5m",
            Move::Descend10 => "descend-10m",
            Move::Climb3 => "climb-3m",
            Move::Lateral3 => "lateral-3m",
            Move::Lateral5 => "lateral-5m",
            Move::Diagonal => "diagonal",
            Move::Yaw180 => "yaw-180",
            Move::Stop5 => "stop-5mps",
        }
    }

    /// The move called `name`.
    pub fn from_name(name: &str) -> Option<Move> {
        Move::ALL.into_iter().find(|m| m.as_str() == name)
    }

    /// `--move`'s parser.
    pub fn parse(name: &str) -> Result<Move, crate::names::UnknownName> {
        Move::from_name(name).ok_or_else(|| {
            crate::names::UnknownName::new("move", name, Move::ALL.map(Move::as_str))
        })
    }

    /// Start point (before the 1 cm offset), goal, start velocity and goal
    /// yaw.
    pub fn geometry(self) -> ([f64; 3], [f64; 3], [f64; 3], f64) {
        let z = [0.0; 3];
        match self {
            Move::Descend3 => ([0.0, 0.0, 4.0], [0.0, 0.0, 1.0], z, 0.0),
            Move::Descend5 => ([0.0, 0.0, 6.0], [0.0, 0.0, 1.0], z, 0.0),
            Move::Descend10 => ([0.0, 0.0, 11.0], [0.0, 0.0, 1.0], z, 0.0),
            Move::Climb3 => ([0.0, 0.0, 1.0], [0.0, 0.0, 4.0], z, 0.0),
            Move::Lateral3 => ([0.0, 0.0, 2.0], [3.0, 0.0, 2.0], z, 0.0),
            Move::Lateral5 => ([0.0, 0.0, 2.0], [5.0, 0.0, 2.0], z, 0.0),
            Move::Diagonal => ([0.0, 0.0, 4.0], [2.0, 2.0, 1.0], z, 0.0),
            Move::Yaw180 => ([0.0, 0.0, 2.0], [0.0, 0.0, 2.0], z, core::f64::consts::PI),
            Move::Stop5 => ([0.0, 0.0, 2.0], [0.0, 0.0, 2.0], [5.0, 0.0, 0.0], 0.0),
        }
    }
}

/// `apm reproduce`'s variants: one per move.
pub fn variants(_: &'static Entry) -> Vec<ScenarioOptions> {
    Move::ALL
        .into_iter()
        .map(|m| ScenarioOptions {
            motion: Some(m),
            ..ScenarioOptions::default()
        })
        .collect()
}

/// The metrics of one move's run.
pub fn metrics(mv: Move, run: &Run) -> Vec<(&'static str, f64)> {
    let (start, goal, _, yaw_goal) = mv.geometry();
    let goal = Vector3::from(goal);
    let r = &run.records;
    let end = r.last().map_or(0.0, |x| x.time_s);
    let err = |x: &apm_plant::StepRecord<f64>| (x.truth.position_world - goal).norm();
    let yaw_err = |x: &apm_plant::StepRecord<f64>| wrap_pi(true_rpy(x)[2] - yaw_goal).abs();
    let final_error = mean_over(r, DURATION_S - 2.0, DURATION_S, err);
    let top = start[2].max(goal.z);
    let overshoot = max_over(r, 0.0, DURATION_S, |x| x.truth.position_world.z - top).max(0.0);
    // The last record outside the band; settled after it (NaN if the run
    // ended outside, or early).
    let outside = r
        .iter()
        .rposition(|x| err(x) > SETTLE_M || (mv == Move::Yaw180 && yaw_err(x) > SETTLE_YAW_RAD));
    let settling = if run.crash.is_some() || end < DURATION_S - 0.1 {
        f64::NAN
    } else {
        match outside {
            None => 0.0,
            Some(k) if k + 1 < r.len() => r[k + 1].time_s,
            Some(_) => f64::NAN,
        }
    };
    let peak_tilt = max_over(r, 0.0, DURATION_S, tilt_rad);
    let min_height = -max_over(r, 0.0, DURATION_S, |x| -x.truth.position_world.z);
    vec![
        ("start_z_m", start[2]),
        ("goal_z_m", goal.z),
        ("final_error_m", final_error),
        ("overshoot_m", overshoot),
        ("settling_time_s", settling),
        ("peak_tilt_rad", peak_tilt),
        ("min_height_m", min_height),
    ]
}

/// Flies one move.
pub fn fly(
    entry: &'static Entry,
    options: &ScenarioOptions,
    mv: Move,
) -> Result<Run, ScenarioError> {
    let mut controller = build(entry, options)?;
    let (start, goal, v0, yaw_goal) = mv.geometry();
    let mut config = options.plant_config(options.seed)?;
    config.crash = config
        .crash
        .in_arena(Vector3::from(ARENA_MIN_M), Vector3::from(ARENA_MAX_M));
    let mut plant = Plant::new(config).map_err(crate::run::SimError::Plant)?;
    let p0 = Vector3::from(start) + Vector3::from(START_OFFSET_M);
    plant
        .reset_hover(p0, 0.0, &ArmPose::workspace_centre())
        .map_err(crate::run::SimError::Plant)?;
    if v0 != [0.0; 3] {
        let mut s = *plant.state();
        s.velocity_world = Vector3::from(v0);
        plant.set_state(s);
    }
    let plant = super::armed(NAME, plant, options)?;
    let goal = Vector3::from(goal);
    Ok(simulate(
        controller.as_mut(),
        plant,
        100.0,
        options.duration_s(DURATION_S),
        |_| Setpoint::hover(goal, yaw_goal),
        |_, _| {},
    )?)
}

/// Runs the scenario: the move of `options.motion`, or all of them (the
/// worst of each metric).
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    if let Some(mv) = options.motion {
        let run = fly(entry, options, mv)?;
        let metrics = metrics(mv, &run);
        return Ok(outcome(
            NAME,
            entry,
            options,
            metrics,
            vec![(format!("moves-{}", mv.as_str()), run)],
        ));
    }
    let mut runs = Vec::new();
    let mut worst: Vec<(&'static str, f64)> = Vec::new();
    for mv in Move::ALL {
        let run = fly(entry, options, mv)?;
        let m = metrics(mv, &run);
        for (k, v) in m.into_iter().skip(2) {
            match worst.iter_mut().find(|(n, _)| *n == k) {
                // The worst: largest error, overshoot, settling time and
                // tilt (NaN, never settled, is the worst), lowest height.
                Some((_, w)) => {
                    *w = if k == "min_height_m" {
                        w.min(v)
                    } else if w.is_nan() || v.is_nan() {
                        f64::NAN
                    } else {
                        w.max(v)
                    }
                }
                None => worst.push((k, v)),
            }
        }
        runs.push((format!("moves-{}", mv.as_str()), run));
    }
    Ok(outcome(NAME, entry, options, worst, runs))
}
