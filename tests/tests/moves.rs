//! The flight envelope on the full plant: every registered controller
//! survives every move of the `moves` family (`apm_sim::scenarios::moves`)
//! on the lab and the ideal plant: no crash, never more than 0.5 m above
//! the higher of start and goal, within 0.2 m of the goal after 30 s, and
//! settled into 0.1 m except where the report says why not (paper-soft's
//! soft admittance holds the lab plant's disturbances 0.15 m off).

use apm_plant::Realism;
use apm_sim::envelope::{self, MoveRow};

fn check(rows: &[MoveRow], realism: Realism) {
    assert_eq!(
        rows.len(),
        13 * 9,
        "{realism:?}: every controller × move ran"
    );
    for r in rows {
        let what = format!("{realism:?} {} {}", r.controller, r.motion.as_str());
        assert_eq!(r.crash, None, "{what}: crashed");
        assert!(r.overshoot_m <= 0.5, "{what}: climbed {} m", r.overshoot_m);
        assert!(r.final_error_m <= 0.2, "{what}: {} m off", r.final_error_m);
        let soft_on_lab = realism == Realism::Lab && r.controller == "paper-soft";
        assert!(
            r.settling_time_s.is_finite() || soft_on_lab,
            "{what}: never within 0.1 m"
        );
        assert!(
            r.peak_tilt_rad < 0.7,
            "{what}: tilted {} rad",
            r.peak_tilt_rad
        );
    }
}

#[test]
fn every_controller_survives_every_move_on_both_plants() {
    for realism in [Realism::Lab, Realism::Ideal] {
        let rows = envelope::run_all(1, 2, realism);
        check(&rows, realism);
    }
}
