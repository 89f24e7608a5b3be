//! The flight-envelope section of `report.md`: [`apm_sim::envelope`]'s rows
//! as one compact matrix per plant.

use apm_sim::envelope::*;
use apm_sim::registry;
use apm_sim::scenarios::moves::Move;
use std::fmt::Write as _;

/// One cell: the settling time (or the error left when it never settles),
/// the overshoot above start and goal when above 5 cm, or the crash.
fn cell(r: &MoveRow) -> String {
    if let Some((cause, t)) = r.crash {
        return format!("**crashed** ({cause}, {t:.2} s)");
    }
    let mut s = if r.settling_time_s.is_finite() {
        format!("{:.1} s", r.settling_time_s)
    } else {
        format!("unsettled, {:.2} m off", r.final_error_m)
    };
    if r.overshoot_m > 0.05 {
        let _ = write!(s, ", +{:.2} m", r.overshoot_m);
    }
    s
}

/// The markdown matrix of `rows` (one plant): a row per controller, a
/// column per move, the worst tilt at the end.
pub fn render_matrix(rows: &[MoveRow]) -> String {
    let mut t = String::from("| controller |");
    for m in Move::ALL {
        let _ = write!(t, " {} |", m.as_str());
    }
    t.push_str(" peak tilt |\n|---|");
    for _ in Move::ALL {
        t.push_str("---|");
    }
    t.push_str("---:|\n");
    for entry in registry::all() {
        let mine: Vec<&MoveRow> = rows.iter().filter(|r| r.controller == entry.name).collect();
        if mine.is_empty() {
            continue;
        }
        let _ = write!(t, "| {} |", entry.name);
        for m in Move::ALL {
            match mine.iter().find(|r| r.motion == m) {
                Some(r) => {
                    let _ = write!(t, " {} |", cell(r));
                }
                None => t.push_str(" — |"),
            }
        }
        let tilt = mine
            .iter()
            .map(|r| r.peak_tilt_rad)
            .fold(f64::NEG_INFINITY, f64::max);
        let _ = writeln!(t, " {:.0}° |", tilt.to_degrees());
    }
    t
}

/// The report's section: both plants, and what the cells mean.
pub fn render_section(lab: &[MoveRow], ideal: &[MoveRow]) -> String {
    let count = |rows: &[MoveRow]| {
        (
            rows.len(),
            rows.iter().filter(|r| r.crash.is_some()).count(),
            rows.iter()
                .filter(|r| r.crash.is_none() && !r.settling_time_s.is_finite())
                .count(),
            rows.iter().map(|r| r.overshoot_m).fold(0.0f64, f64::max),
        )
    };
    let mut s = String::from("\n## Flight envelope: the `moves` family\n\n");
    s.push_str(
        "Every controller, from rest 1 cm off the start, its setpoint stepped to the goal at \
         t = 0, 30 s, in a 60 m × 60 m × 40 m arena (leaving it is a crash): descend 3, 5 and \
         10 m to 1 m, climb 3 m, 3 and 5 m sideways, a diagonal (3 m down, 2 m along x and y), \
         a 180° yaw in place and a stop from 5 m/s. A cell gives the settling time into 0.1 m \
         (and 0.05 rad for the yaw), or the error left after 30 s when it never settles, the \
         overshoot above the higher of start and goal when it passes 5 cm, or the crash. \
         Thrust saturation: vertical priority (`apm_core::laws::decomposition`); far setpoints: \
         the 2 m/s approach-speed limit (`apm_core::laws::position_pd`).\n",
    );
    for (name, rows) in [("lab", lab), ("ideal", ideal)] {
        let (n, crashed, unsettled, top) = count(rows);
        let _ = write!(
            s,
            "\n### {name} plant\n\n{n} runs: {crashed} crashed, {unsettled} never within 0.1 m, \
             largest climb above start and goal {top:.3} m.\n\n"
        );
        s.push_str(&render_matrix(rows));
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_say_what_happened() {
        let r = MoveRow {
            controller: "paper-stiff",
            motion: Move::Descend3,
            crash: None,
            final_error_m: 0.01,
            overshoot_m: 0.0,
            settling_time_s: 1.53,
            peak_tilt_rad: 0.1,
        };
        assert_eq!(cell(&r), "1.5 s");
        let slow = MoveRow {
            settling_time_s: f64::NAN,
            final_error_m: 0.147,
            overshoot_m: 0.2,
            ..r.clone()
        };
        assert_eq!(cell(&slow), "unsettled, 0.15 m off, +0.20 m");
        let crash = MoveRow {
            crash: Some(("ground", 4.2)),
            ..r.clone()
        };
        assert_eq!(cell(&crash), "**crashed** (ground, 4.20 s)");
        let table = render_matrix(&[r]);
        assert!(table.contains("| paper-stiff | 1.5 s | — |"), "{table}");
        assert!(table.trim_end().ends_with("| 6° |"), "{table}");
    }
}
