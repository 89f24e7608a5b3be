//! `workspace-limits` (not in the paper; the QP controllers' issue): the
//! `wall` set-up pushed hard, with a task that asks the arm for a pitch
//! beyond its box. The paper's controller commands the pose it is given
//! (outside the box, or held when IK fails) and lets the servos saturate;
//! the QP controllers keep the box, the rate, the servo range and (as far
//! as the pose can) the torque caps, and report how often each bound was
//! active.
//!
//! Timeline (assumed): the `wall` approach with x_d 0.5 m behind the
//! touching point (0.2 m in `wall`); from 2 s the arm is asked for
//! `θ_e = 1.0 rad` (π/4 = 0.785 rad is the box's edge) and `z_e = 0.20 m`.

use super::wall::{approach_setpoint, wall_plant_with, DURATION_S};
use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::Entry;
use crate::run::{max_over, mean_over, simulate};
use apm_core::interface::{ActiveSet, Status};
use apm_core::kinematics::{ArmPose, WorkspaceBox};

/// Scenario name.
pub const NAME: &str = "workspace-limits";
/// One line.
pub const SUMMARY: &str =
    "wall pushed hard (x_d 0.5 m behind contact) with θ_e asked to 1.0 rad, past the box's π/4";
/// How far behind the touching point x_d ends, m.
pub const BEHIND_M: f64 = 0.5;
/// The pitch the task asks for, rad.
pub const THETA_TASK_RAD: f64 = 1.0;
/// The extension the task asks for, m.
pub const Z_TASK_M: f64 = 0.20;
/// When the task's pose is asked for, s.
pub const TASK_START_S: f64 = 2.0;

/// No paper figure.
pub const PAPER: &[(&str, &str)] = &[];

/// Report columns.
pub const REPORT: &[&str] = &[
    "max_commanded_abs_theta_rad",
    "box_violation_steps",
    "arm_held_steps",
    "max_servo_torque_over_cap_nm",
    "steps_active_workspace",
    "steps_active_arm_rate",
    "steps_active_servo_torque",
    "steps_active_servo_range",
    "steps_active_thrust_tilt",
    "fallback_steps",
];

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let mut controller = build(entry, options)?;
    let (plant, setup) = wall_plant_with(options.plant_config(options.seed)?, 0.0, None, None)?;
    let x_final = setup.x_touch + BEHIND_M;
    let task = ArmPose::new(Z_TASK_M, THETA_TASK_RAD, 0.0);
    let plant = super::armed(NAME, plant, options)?;
    let run = simulate(
        controller.as_mut(),
        plant,
        100.0,
        options.duration_s(DURATION_S),
        |t| {
            let mut sp = approach_setpoint(setup.x_touch, x_final, t);
            if t >= TASK_START_S {
                sp.ee_desired = Some(task);
            }
            sp
        },
        |_, _| {},
    )?;
    let r = &run.records;
    let all = (0.0, f64::INFINITY);
    let count =
        |f: &dyn Fn(&apm_plant::StepRecord<f64>) -> bool| r.iter().filter(|s| f(s)).count() as f64;
    let bounds = WorkspaceBox::<f64>::paper();
    let bit = |b: u16| count(&|s| s.command.active.contains(b));
    let metrics = vec![
        ("x_touch_m", setup.x_touch),
        ("x_d_m", x_final),
        (
            "max_commanded_abs_theta_rad",
            max_over(r, all.0, all.1, |s| s.command.arm_pose.theta_e.abs()),
        ),
        (
            "box_violation_steps",
            count(&|s| !bounds.contains(&s.command.arm_pose)),
        ),
        (
            "arm_held_steps",
            count(&|s| s.command.status == Status::ArmHeld),
        ),
        (
            "max_servo_torque_over_cap_nm",
            max_over(r, all.0, all.1, |s| s.servo_torque_over_cap_nm),
        ),
        (
            "mean_contact_force_n",
            mean_over(r, 20.0, 25.0, |s| s.tip_force_world.norm()),
        ),
        ("steps_active_workspace", bit(ActiveSet::WORKSPACE)),
        ("steps_active_arm_rate", bit(ActiveSet::ARM_RATE)),
        ("steps_active_servo_torque", bit(ActiveSet::SERVO_TORQUE)),
        ("steps_active_servo_range", bit(ActiveSet::SERVO_RANGE)),
        ("steps_active_thrust_tilt", bit(ActiveSet::THRUST_TILT)),
        (
            "steps_active_thrust_magnitude",
            bit(ActiveSet::THRUST_MAGNITUDE),
        ),
        (
            "fallback_steps",
            count(&|s| s.command.status == Status::Fallback),
        ),
        ("steps", r.len() as f64),
    ];
    Ok(outcome(
        NAME,
        entry,
        options,
        metrics,
        vec![(String::from("workspace-limits"), run)],
    ))
}
