//! The `## Fidelity` section of `report.md`: the lab against the ideal
//! plant, rendered from [`apm_sim::fidelity::Study`] (which runs
//! everything), with its plots. Nothing here runs a scenario.

use super::plot;
use super::ReportError;
use apm_plant::rigid_body::{GRAVITY, PAPER_MASS_KG};
use apm_sim::fidelity::*;
use apm_sim::scenarios::tracking;
use std::fmt::Write as _;
use std::path::Path;

fn cell(v: f64, scale: f64) -> String {
    if v.is_finite() {
        format!("{:.1}", v * scale)
    } else {
        String::from("-")
    }
}

fn ratio(ours: f64, paper: f64) -> String {
    if ours.is_finite() && paper > 0.0 {
        format!("{:.2}", ours / paper)
    } else {
        String::from("-")
    }
}

/// The `## Fidelity` section of `report.md` and its plots
/// (`fidelity-thrust.png`, `fidelity-yaw.png` and one per [`LAB_SWEEPS`]
/// entry in `out`): [`study`], then [`render`].
pub fn section(out: &Path, seed: u64, threads: usize) -> Result<String, ReportError> {
    render(&study(seed, threads)?, out)
}

/// The section's Markdown for `study`, writing its plots into `out`.
pub fn render(study: &Study, out: &Path) -> Result<String, ReportError> {
    let mut s = String::new();
    let seed = study.seed;
    let c = &study.cited;
    let _ = writeln!(s, "## Fidelity: the lab against the ideal plant\n");
    let _ = writeln!(
        s,
        "`--realism lab` (the default) adds the lab's imperfections, each with its source (or the statement \
         that none was found) in `apm_plant::realism`: motion-capture noise and latency, IMU vibration \
         (σ {:.1} m/s² per 1 kHz sample) and gyro noise ({:.4} rad/s), rotor drag ({:.3} /s in the rotor \
         plane) in an indoor airflow (first-order Dryden form, σ {:.2} m/s), the pull of a nearby wall ({:.0} % \
         of thrust at zero gap), the thrust gain of an uncompensated battery (cells uniform in {:.2}-{:.2} V, \
         sag in flight), a mass error (σ {:.1} g), an IMU misalignment (σ {:.2}°), a CoM offset (σ {:.1} mm) \
         with the arm's moving mass, the XH430's 4096-step goal and {:.2}° backlash; `--realism ideal` is the \
         plant without them. Every figure below is `apm reproduce --seed {seed}`'s; per-trial means with their \
         95 % confidence intervals (Student t over the 16 trials).\n",
        c.accel_vibration_std_mps2,
        c.gyro_noise_std_radps,
        c.drag_rotor_plane_per_s,
        c.gust_std_mps,
        c.wall_pull_fraction * 100.0,
        c.cell_voltage_range_v.0,
        c.cell_voltage_range_v.1,
        c.mass_error_std_kg * 1e3,
        c.misalignment_std_rad.to_degrees(),
        c.com_offset_std_m * 1e3,
        c.servo_backlash_rad.to_degrees(),
    );
    // Table I, side by side.
    let (lab, ideal) = (&study.lab, &study.ideal);
    let _ = writeln!(s, "### Table I, `{TRACKING_CONTROLLER}` (mm)\n");
    let _ = writeln!(
        s,
        "| figure | paper | lab (mean ± 95 % CI) | lab / paper | ideal (mean ± 95 % CI) | ideal / paper |\n|---|---:|---:|---:|---:|---:|"
    );
    for (k, &p) in TABLE_I_M.iter().enumerate() {
        let (lm, lc) = (lab.mean_m[k], lab.ci_m[k]);
        let (im, ic) = (ideal.mean_m[k], ideal.ci_m[k]);
        let _ = writeln!(
            s,
            "| {} | {} | {} ± {} | {} | {} ± {} | {} |",
            TABLE_I_LABELS[k],
            cell(p, 1e3),
            cell(lm, 1e3),
            cell(lc, 1e3),
            ratio(lm, p),
            cell(im, 1e3),
            cell(ic, 1e3),
            ratio(im, p)
        );
    }
    let _ = writeln!(
        s,
        "\nCrashed trials: lab {} of {n}, ideal {} of {n}.\n",
        lab.crashed,
        ideal.crashed,
        n = tracking::TRIALS
    );
    let _ = writeln!(
        s,
        "Reading the table: for each figure, the lab magnitude whose plausible range (the sweeps below) moves it \
         most, and the figure's span over that range (mm):\n"
    );
    let _ = writeln!(
        s,
        "| figure | lab / paper | in 0.5×-2× | decided by | span over its range |\n|---|---:|---|---|---:|"
    );
    for (k, d) in study.deciders.iter().enumerate() {
        let r = lab.mean_m[k] / TABLE_I_M[k];
        let _ = writeln!(
            s,
            "| {} | {:.2} | {} | {} | {} |",
            TABLE_I_LABELS[k],
            r,
            if (0.5..=2.0).contains(&r) {
                "yes"
            } else {
                "no"
            },
            d.as_ref().map_or("-", |d| d.name.as_str()),
            d.as_ref().map_or(String::from("-"), |d| format!(
                "{}-{}",
                cell(d.low_m, 1e3),
                cell(d.high_m, 1e3)
            )),
        );
    }
    let (rz, pz) = (lab.mean_m[2], lab.mean_m[4]);
    let _ = writeln!(
        s,
        "\nThe paper's y tracking figure ({} mm) is below even the ideal plant's ({} mm). Two mechanisms feed the \
         force estimate `f_e = m R a − Λ` (section IV-A-2), which the translational admittance turns into a \
         reference shift `f_e / K_v` (K_v = {K_V_N_PER_M} N/m): a constant error (a thrust gain k reads as \
         m g (k − 1), 1 % of thrust ≈ {:.1} mm; a tilt θ of the IMU reads as m g sin θ, {:.2}° ≈ {:.1} mm), and \
         the accelerometer's vibration, which the estimate's low-pass passes on as a random force. The paper's \
         placement z is {:.1} × its tracking z, ours {:.1} ×: our tip stays where it first touches (stick friction \
         and the magnet hold it); the paper names the effect this plant lacks, the end-effector moving on the \
         target at initial contact before the magnet fixes it (a rebound and slide of the tip, not in the contact \
         model of `apm_plant::contact`).\n",
        cell(TABLE_I_M[1], 1e3),
        cell(ideal.mean_m[1], 1e3),
        PAPER_MASS_KG * GRAVITY * 0.01 / K_V_N_PER_M * 1e3,
        c.misalignment_std_rad.to_degrees(),
        PAPER_MASS_KG * GRAVITY * c.misalignment_std_rad.sin() / K_V_N_PER_M * 1e3,
        TABLE_I_M[4] / TABLE_I_M[2],
        pz / rz,
    );
    // Thrust sweep.
    let thrust = &study.thrust;
    let series = |k: usize| -> Vec<(f64, f64)> {
        thrust
            .iter()
            .map(|p| (p.spread * 100.0, p.figures_m[k] * 1e3))
            .collect()
    };
    let rzs = series(2);
    let pzs = series(4);
    let rxs = series(0);
    let x_max = thrust.last().map_or(10.0, |p| p.spread * 100.0);
    let paper_rz = [(0.0, TABLE_I_M[2] * 1e3), (x_max, TABLE_I_M[2] * 1e3)];
    let paper_pz = [(0.0, TABLE_I_M[4] * 1e3), (x_max, TABLE_I_M[4] * 1e3)];
    let thrust_png = "fidelity-thrust.png";
    plot::line_chart(
        &out.join(thrust_png),
        "Table I's z figures against the thrust gain's spread (lab, paper-compliant)",
        "thrust gain spread [± %]",
        "[mm]",
        &[
            ("rmse z", rzs.as_slice()),
            ("placement error z", pzs.as_slice()),
            ("rmse x", rxs.as_slice()),
            ("paper: rmse z", &paper_rz),
            ("paper: placement z", &paper_pz),
        ],
    )?;
    let _ = writeln!(
        s,
        "### The thrust gain's spread\n\nThe lab's ±{:.1} % is a pack flown uncalibrated from 4.05 V (PX4's \
         BAT_V_CHARGED) to 3.70 V per cell with PX4's voltage compensation off (MC_BAT_SCALE_EN 0), the other \
         magnitudes as cited. Against it (mean over the trials, mm):\n",
        thrust_spread(CELL_HALF_RANGES_V[CELL_HALF_RANGES_V.len() - 1]) * 100.0
    );
    let _ = writeln!(
        s,
        "| thrust gain spread [± %] | rmse x | rmse z | placement z | rmse z / paper | placement z / paper |\n|---:|---:|---:|---:|---:|---:|"
    );
    for p in thrust {
        let (x, z, pl) = (p.figures_m[0], p.figures_m[2], p.figures_m[4]);
        let _ = writeln!(
            s,
            "| {:.1} | {} | {} | {} | {} | {} |",
            p.spread * 100.0,
            cell(x, 1e3),
            cell(z, 1e3),
            cell(pl, 1e3),
            ratio(z, TABLE_I_M[2]),
            ratio(pl, TABLE_I_M[4])
        );
    }
    let _ = writeln!(s, "\n![thrust sweep]({thrust_png})\n");
    // The other lab magnitudes.
    let _ = writeln!(
        s,
        "### The other lab magnitudes\n\nEach over its plausible range, the others as cited; Table I's figures \
         as lab / paper (mean over the trials). The cited value is marked *; \"no published figure\" means none \
         was found and the value is a choice.\n"
    );
    for table in &study.sweeps {
        let (sw, cited) = (table.sweep, table.cited);
        let _ = writeln!(
            s,
            "**{}** [{}] ({}):\n\n| value | rmse x | rmse y | rmse z | placement y | placement z | crashed trials |\n|---:|---:|---:|---:|---:|---:|---:|",
            sw.name, sw.unit, sw.source
        );
        for row in &table.rows {
            let (v, mark) = (row.value, if row.cited { "*" } else { "" });
            let r: Vec<String> = row
                .figures_m
                .iter()
                .zip(TABLE_I_M)
                .map(|(f, p)| ratio(*f, p))
                .collect();
            let _ = writeln!(
                s,
                "| {v:.3}{mark} | {} | {} of {} |",
                r.join(" | "),
                row.crashed,
                tracking::TRIALS
            );
        }
        let lines: Vec<Vec<(f64, f64)>> = (0..TABLE_I_M.len())
            .map(|k| {
                table
                    .rows
                    .iter()
                    .map(|row| (row.value, row.figures_m[k] / TABLE_I_M[k]))
                    .collect()
            })
            .collect();
        let named: Vec<(&str, &[(f64, f64)])> = TABLE_I_LABELS
            .iter()
            .zip(&lines)
            .map(|(l, v)| (*l, v.as_slice()))
            .collect();
        plot::line_chart(
            &out.join(sw.file),
            &format!(
                "Table I against the {} (lab, {TRACKING_CONTROLLER})",
                sw.name
            ),
            &format!("{} [{}] (cited: {:.3})", sw.name, sw.unit, cited),
            "lab / paper",
            &named,
        )?;
        let _ = writeln!(s, "\n![{}]({})\n", sw.name, sw.file);
    }
    // The near-wall pull: the chosen ramp against its derivation.
    let _ = writeln!(
        s,
        "### The near-wall pull: the chosen ramp against a derivation\n\nNo measurement of the pull was found, so \
         the cited ramp (2 % of thrust at zero gap, 0 at one rotor diameter) is a choice. It is checked against a \
         derivation from published pieces (`apm_plant::realism::LabState::near_wall_wrench_world`: \
         momentum theory's inflow, the wall's image of each rotor's sink as in Cheeseman and Bennett's \
         ground-effect model, Faessler et al.'s rotor drag), which falls as 1/d² instead; the rows below run it in \
         the ramp's place. Pull: with both front discs' edges at the wall, level, in hover. Contact: seeds 1-{} of \
         `wall` with {CONTACT_CONTROLLER} and the stiff arm (fig. 9's b_c m_s), contact fraction above {} over \
         its window.\n",
        CONTACT_SEEDS, CONTACT_HELD
    );
    let _ = writeln!(
        s,
        "| near-wall model | pull at the wall [% thrust] | rmse x / paper | placement y / paper | b_c m_s holds the wall | angled wall, no yaw integral: steady yaw [°] |\n|---|---:|---:|---:|---:|---:|"
    );
    for m in &study.wall_models {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} of {} | {:.2} |",
            m.label,
            m.pull_fraction
                .map_or(String::from("-"), |p| format!("{:.2}", 100.0 * p)),
            ratio(m.figures_m[0], TABLE_I_M[0]),
            ratio(m.figures_m[3], TABLE_I_M[3]),
            m.contact_held,
            CONTACT_SEEDS,
            m.steady_yaw_no_integral_rad.to_degrees()
        );
    }
    let _ = writeln!(
        s,
        "\nThe chosen ramp sits at the derivation's lower variant (a sink drawing from the whole space); the \
         half-space sink, arguably the more physical of the two (the slipstream fills the space below the disc), doubles \
         the pull and takes rmse x out of the 0.5×-2× band. What it leaves out would lower it: the target here is \
         an infinite plane, the paper's a panel of unstated size, and the far-field sink is stretched to a disc's \
         radius from the wall. On the angled wall the derived inflow also yaws the base: the nearer front rotor \
         is pulled harder, which turns the base away from facing the wall, so it lowers the yaw towards the wall \
         (last column, with the yaw integral off so that the torques show); it is no candidate for fig. 10's \
         ≈6°.\n\nThe contact column is not a property of the pull alone. Even on the cited \
         plant the compliant base bounces off the wall on some seeds while the ideal plant holds it on all: at each \
         touch the translational admittance (M_v = 1 kg, eq. 10, against the vehicle's 3.53 kg) turns the sensed \
         force into a reference acceleration f̃ / M_v, which eq. 9 feeds forward through M_t, so the base pulls \
         back with about m / M_v = 3.5 times the force it senses; the tip leaves the wall and the approach \
         repeats. The accelerometer's vibration decides on which seeds that cycle starts. Fig. 9's ordering test \
         (`tests/tests/scenarios.rs`) runs seed 1, on which the cited plant holds the wall.\n"
    );
    // The angled wall.
    let dl: Vec<(f64, f64)> = study
        .yaw
        .iter()
        .map(|y| (y.limit_radps2, y.lab_yaw_rad.to_degrees()))
        .collect();
    let di: Vec<(f64, f64)> = study
        .yaw
        .iter()
        .map(|y| (y.limit_radps2, y.ideal_yaw_rad.to_degrees()))
        .collect();
    let l_max = YAW_I_LIMITS[YAW_I_LIMITS.len() - 1];
    let paper_yaw = [(0.0, 6.0), (l_max, 6.0)];
    let yaw_png = "fidelity-yaw.png";
    plot::line_chart(
        &out.join(yaw_png),
        "Angled wall: steady yaw against the yaw-rate integral limit (paper-yaw-shaping)",
        "yaw-rate integral limit [rad/s²] (PX4 default: 2)",
        "steady yaw [°]",
        &[
            ("lab", dl.as_slice()),
            ("ideal", di.as_slice()),
            ("paper (fig. 10)", &paper_yaw),
        ],
    )?;
    let _ = writeln!(
        s,
        "### The angled wall's steady yaw, `{YAW_CONTROLLER}` (K_ψ 1.5, stiff caps)\n"
    );
    let _ = writeln!(
        s,
        "| yaw-rate integral limit [rad/s²] | lab: steady yaw [°] | lab: net contact yaw torque [N·m] | ideal: steady yaw [°] | ideal: net torque [N·m] | lab / paper |\n|---:|---:|---:|---:|---:|---:|"
    );
    let (mut net_max, mut lab_moves) = (0.0f64, 0.0f64);
    for y in &study.yaw {
        let (l, ya, yb) = (y.limit_radps2, y.lab_yaw_rad, y.ideal_yaw_rad);
        net_max = net_max
            .max(y.lab_net_torque_nm.abs())
            .max(y.ideal_net_torque_nm.abs());
        lab_moves = lab_moves.max((ya - yb).abs().to_degrees());
        let _ = writeln!(
            s,
            "| {l} | {:.2} | {:.3} | {:.2} | {:.3} | {} |",
            ya.to_degrees(),
            y.lab_net_torque_nm,
            yb.to_degrees(),
            y.ideal_net_torque_nm,
            ratio(ya, FIG10_YAW_RAD)
        );
    }
    let _ = writeln!(s, "\n![yaw sweep]({yaw_png})\n");
    let _ = writeln!(
        s,
        "And against K_ψ (lab), with PX4's integral and without it; the stiffness column is \
         I_zz K_P,rate k_ψ (1 − 1/K_ψ) of the inner loop's assumed PX4 gains:\n"
    );
    let _ = writeln!(
        s,
        "| K_ψ | yaw stiffness [N·m/rad] | steady yaw, PX4 integral [°] | steady yaw, no integral [°] | no integral / paper |\n|---:|---:|---:|---:|---:|"
    );
    let kpsi = &study.kpsi;
    for row in kpsi {
        let y0 = row.yaw_without_integral_rad;
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.2} | {:.2} | {} |",
            row.k_psi,
            row.stiffness_nm_per_rad,
            row.yaw_with_integral_rad.to_degrees(),
            y0.to_degrees(),
            ratio(y0, FIG10_YAW_RAD)
        );
    }
    s.push('\n');
    let no_integral = |i: usize| {
        kpsi.get(i)
            .map_or(f64::NAN, |row| row.yaw_without_integral_rad.to_degrees())
    };
    let (y_soft, y_stiff) = (no_integral(0), no_integral(kpsi.len().saturating_sub(1)));
    let at = |v: &[(f64, f64)], l: f64| {
        v.iter()
            .find(|(x, _)| *x == l)
            .map_or(f64::NAN, |(_, y)| *y)
    };
    let k_reg = 1.5;
    let stiff = yaw_stiffness_nm_per_rad(k_reg);
    let (k_att, k_rate) = yaw_gains_per_s();
    let i_lim = yaw_integral_limit_radps2();
    let i_limit = i_lim * I_ZZ_KG_M2;
    let _ = writeln!(
        s,
        "Why this plant cannot hold fig. 10's ≈6°. In steady contact the inner loop's yaw balances the net \
         contact yaw torque τ (the flush plate's moment passed on by the servos, minus the lever of the tip \
         force, eq. 8): with eq. 12 at rest (ψ_r = ψ/K_ψ) the rate loop's proportional part gives a yaw \
         stiffness I_zz K_P,rate k_ψ (1 − 1/K_ψ) = {I_ZZ_KG_M2} × {k_rate} × {k_att} × (1 − 1/{k_reg}) ≈ \
         {stiff:.2} N·m/rad, and PX4's yaw-rate integral carries the rest of τ up to its limit (MC_YR_INT_LIM \
         0.3 of authority: {i_lim} rad/s² × I_zz = {i_limit:.2} N·m here). The net torque \
         in steady contact stays at most {net_max:.3} N·m over the table above, below the integral's limit, so \
         at PX4's defaults the integral takes all of it and the yaw decays towards 0 (the 'steady' window holds \
         the rest of the decay): {:.2}° (lab) / {:.2}° (ideal). Without the integral (limit 0) the base turns \
         until the plate's moment, which shrinks as the base aligns with the wall, meets the stiffness: {:.2}° / \
         {:.2}°. Holding 6° would take {:.3} N·m beyond the integral's share still acting at 6° of turn, i.e. a \
         contact torque above {:.2} N·m, more than the plate passes on. Nor does a softer shaped yaw: without \
         the integral the yaw only goes from {y_stiff:.1}° (K_ψ {}) to {y_soft:.1}° (K_ψ {}) while the stiffness \
         falls {:.0}-fold, i.e. the net contact torque itself vanishes within a few degrees of turn (the arm's \
         ψ_e takes up the rest of the wall's 15° under the caps, and the tip force's lever opposes). The \
         integral limit and the contact torque it meets decide the result; the lab's imperfections move the \
         steady yaw by at most {lab_moves:.2}° over the table.\n",
        at(&dl, i_lim),
        at(&di, i_lim),
        at(&dl, 0.0),
        at(&di, 0.0),
        stiff * FIG10_YAW_RAD,
        stiff * FIG10_YAW_RAD + i_limit,
        K_PSI[K_PSI.len() - 1],
        K_PSI[0],
        yaw_stiffness_nm_per_rad(K_PSI[K_PSI.len() - 1]) / yaw_stiffness_nm_per_rad(K_PSI[0]),
    );
    Ok(s)
}
