//! PX4 SITL with its SIH simulator as a fixture: find the prebuilt PX4
//! (`../shared/px4-sitl/`, its README says how it was built), start one
//! instance with the SIH parameters of a vehicle description, and stop it
//! by PID whatever happens (on drop too).
//!
//! The instance's ports are loopback only: PX4 listens on `14580 + i` and
//! sends its offboard link to `127.0.0.1:14540 + i`. Instances 1 to 9 are
//! used: from 10 on, `14540 + i` is PX4's ground-station port 14550 and
//! beyond, where every instance's ground-station link also sends (a client
//! there sees several autopilots' frames).
//!
//! **SIH from a description** ([`sih_parameters`]): `SIH_MASS`, `SIH_IXX`,
//! `SIH_IYY`, `SIH_IZZ`, `SIH_T_MAX` (per rotor), `SIH_L_ROLL` and
//! `SIH_L_PITCH` (the arm length), `SIH_KDV` (the linear drag, when the
//! description gives it), and `MPC_THR_HOVER`, the normalised
//! thrust that holds the vehicle. SIH's rotors give `SIH_T_MAX · u` each,
//! linear in the actuator output `u` (`simulator_sih/sih.cpp`), so four of
//! them hold `m g₀` at `u_h = m g₀ / (4 SIH_T_MAX)`: that is PX4's
//! consistent hover estimate and the point of the linear thrust curve
//! ([`thrust_curve`]) `apm fly` sends through.

use apm_adapters::mavlink::thrust::{ThrustCurve, ThrustLimit};
use apm_core::vehicle::VehicleDescription;
use std::path::{Path, PathBuf};
use std::process::Command;

/// PX4's gravity, `CONSTANTS_ONE_G`, m/s² (SIH's).
pub const PX4_GRAVITY_MPS2: f64 = 9.80665;

/// The script of the prebuilt SITL that starts and stops an instance.
pub const RUN_SCRIPT: &str = "run-sih.sh";

/// The instances a fixture may use (see the module docs).
pub const INSTANCES: std::ops::RangeInclusive<u8> = 1..=9;

/// Why PX4 could not be found, configured or started.
#[derive(Debug, thiserror::Error)]
pub enum Px4Error {
    /// No `run-sih.sh` where it was looked for.
    #[error("no PX4 SITL ({RUN_SCRIPT}) found; looked in: {}", .0.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    NotFound(Vec<PathBuf>),
    /// SIH flies a quadrotor only.
    #[error("vehicle: rotor_count = {0}: PX4's SIH airframe is a quadrotor (4 rotors)")]
    RotorCount(u8),
    /// The hover thrust is outside what `MPC_THR_HOVER` takes.
    #[error("vehicle: hover thrust m g / (4 max_thrust_per_rotor_n) = {0:.4} is outside MPC_THR_HOVER's [0.1, 0.8]")]
    HoverThrust(f64),
    /// The instance number is not one of [`INSTANCES`].
    #[error(
        "PX4 instance {0} is not in 1..=9 (from 10 on its offboard port is the ground station's)"
    )]
    Instance(u8),
    /// The start script failed or PX4 did not become ready.
    #[error("PX4 instance {instance} did not start ({why}); its log: {log}")]
    Start {
        /// The instance.
        instance: u8,
        /// What went wrong.
        why: String,
        /// PX4's log file.
        log: String,
    },
    /// I/O.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// The directory holding [`RUN_SCRIPT`]: `given` (`--px4 DIR`), else
/// `$PX4_SITL_DIR`, else `shared/px4-sitl` beside any folder above the
/// working directory or above this executable (the workspace's
/// `../shared/px4-sitl`). The error lists every place looked in.
pub fn locate(given: Option<&Path>) -> Result<PathBuf, Px4Error> {
    let mut tried = Vec::new();
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(g) = given {
        candidates.push(g.to_path_buf());
    } else {
        if let Some(d) = std::env::var_os("PX4_SITL_DIR") {
            candidates.push(PathBuf::from(d));
        }
        let roots = [std::env::current_dir().ok(), std::env::current_exe().ok()];
        for root in roots.iter().flatten() {
            for a in root.ancestors().skip(1) {
                let c = a.join("shared").join("px4-sitl");
                if !candidates.contains(&c) {
                    candidates.push(c);
                }
            }
        }
    }
    for c in candidates {
        if c.join(RUN_SCRIPT).is_file() {
            return Ok(c);
        }
        tried.push(c);
    }
    Err(Px4Error::NotFound(tried))
}

/// The hover's normalised thrust on SIH: `m g₀ / (4 SIH_T_MAX)`.
pub fn hover_thrust(vehicle: &VehicleDescription<f64>) -> f64 {
    vehicle.mass_kg * PX4_GRAVITY_MPS2 / (4.0 * vehicle.max_thrust_per_rotor_n)
}

/// The PX4 parameters (names and values, as `run-sih.sh` takes them from
/// the environment) that make SIH the described vehicle (module docs).
pub fn sih_parameters(
    vehicle: &VehicleDescription<f64>,
) -> Result<Vec<(String, String)>, Px4Error> {
    if vehicle.rotor_count != 4 {
        return Err(Px4Error::RotorCount(vehicle.rotor_count));
    }
    let u_h = hover_thrust(vehicle);
    if !(0.1..=0.8).contains(&u_h) {
        return Err(Px4Error::HoverThrust(u_h));
    }
    let [ixx, iyy, izz] = vehicle.inertia_kg_m2;
    let drag = vehicle.drag_n_s_per_m.map(|d| ("SIH_KDV", d));
    Ok([
        ("SIH_MASS", vehicle.mass_kg),
        ("SIH_IXX", ixx),
        ("SIH_IYY", iyy),
        ("SIH_IZZ", izz),
        ("SIH_T_MAX", vehicle.max_thrust_per_rotor_n),
        ("SIH_L_ROLL", vehicle.arm_length_m),
        ("SIH_L_PITCH", vehicle.arm_length_m),
        ("MPC_THR_HOVER", u_h),
    ]
    .into_iter()
    .chain(drag)
    .map(|(k, v)| (k.to_string(), format!("{v}")))
    .collect())
}

/// The linear newton-to-normalised curve of SIH's rotors: `F(u) = 4
/// SIH_T_MAX u`, through the hover (`m g₀`, [`hover_thrust`]); a thrust
/// beyond `[0, 4 SIH_T_MAX]` is clamped.
pub fn thrust_curve(vehicle: &VehicleDescription<f64>) -> ThrustCurve {
    ThrustCurve {
        hover_thrust: hover_thrust(vehicle),
        hover_force_n: vehicle.mass_kg * PX4_GRAVITY_MPS2,
        linear: 1.0,
        quadratic: 0.0,
        limit: ThrustLimit::Clamp,
    }
}

/// One running PX4 SIH instance, stopped by PID when dropped.
pub struct Instance {
    script: PathBuf,
    pid: Option<u32>,
    /// The instance number (`-i`).
    pub instance: u8,
    /// PX4's working directory (its ULogs are in `log/` under it).
    pub workdir: PathBuf,
    /// The file PX4's output goes to.
    pub log: PathBuf,
}

impl Instance {
    /// Starts instance `instance` of the SITL in `dir` with `parameters`,
    /// working in `workdir` (wiped by the script) and logging to `log`,
    /// and waits until it is ready (at most `wait_s`).
    pub fn start(
        dir: &Path,
        instance: u8,
        workdir: &Path,
        log: &Path,
        parameters: &[(String, String)],
        wait_s: u32,
    ) -> Result<Self, Px4Error> {
        if !INSTANCES.contains(&instance) {
            return Err(Px4Error::Instance(instance));
        }
        let script = dir.join(RUN_SCRIPT);
        let out = Command::new(&script)
            .arg("-d")
            .arg(workdir)
            .arg("-l")
            .arg(log)
            .args(["-i", &instance.to_string(), "--wait", &wait_s.to_string()])
            .envs(parameters.iter().map(|(k, v)| (k.as_str(), v.as_str())))
            .output()?;
        let stdout = String::from_utf8_lossy(&out.stdout);
        let pid = stdout
            .lines()
            .next()
            .and_then(|l| l.trim().parse::<u32>().ok());
        let me = Self {
            script,
            pid,
            instance,
            workdir: workdir.to_path_buf(),
            log: log.to_path_buf(),
        };
        if !out.status.success() || pid.is_none() {
            let why = String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("no output")
                .to_string();
            return Err(Px4Error::Start {
                instance,
                why,
                log: log.display().to_string(),
            });
        }
        Ok(me)
    }

    /// The MAVLink URL `apm fly` connects with.
    pub fn mavlink_url(&self) -> String {
        format!("udpin:127.0.0.1:{}", 14540 + u16::from(self.instance))
    }

    /// The instance's MAVLink system id, which `apm fly --autopilot-system`
    /// must be given: PX4's posix `rcS` sets `MAV_SYS_ID` to the instance
    /// number plus one.
    pub fn system_id(&self) -> u8 {
        self.instance + 1
    }

    /// PX4's PID.
    pub fn pid(&self) -> Option<u32> {
        self.pid
    }

    /// Stops PX4 (SIGTERM, SIGKILL after 10 s); idempotent.
    pub fn stop(&mut self) {
        if let Some(pid) = self.pid.take() {
            let stopped = Command::new(&self.script)
                .args(["--stop", &pid.to_string()])
                .output()
                .is_ok_and(|o| o.status.success());
            if !stopped {
                let _ = Command::new("kill")
                    .args(["-KILL", &pid.to_string()])
                    .status();
            }
        }
    }

    /// Waits until PX4's log holds `needle`, at most `timeout`; whether it
    /// does.
    pub fn wait_for_log(&self, needle: &str, timeout: std::time::Duration) -> bool {
        let until = std::time::Instant::now() + timeout;
        loop {
            if self.log_text().contains(needle) {
                return true;
            }
            if std::time::Instant::now() > until {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    }

    /// PX4's log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use apm_core::vehicle::Vehicle;

    #[test]
    fn the_px4_sih_preset_is_px4s_own_parameters() {
        let v = Vehicle::Px4Sih.description::<f64>();
        let p = sih_parameters(&v).unwrap();
        let get = |k: &str| {
            p.iter()
                .find(|(n, _)| n == k)
                .unwrap()
                .1
                .parse::<f64>()
                .unwrap()
        };
        assert_eq!(get("SIH_MASS"), 1.0);
        assert_eq!(get("SIH_T_MAX"), 5.0);
        assert_eq!(get("SIH_IXX"), 0.025);
        assert_eq!(get("SIH_IZZ"), 0.030);
        assert_eq!(get("SIH_L_ROLL"), 0.2);
        assert_eq!(get("SIH_KDV"), 1.0);
        // m g₀ / (4 T_max) = 9.80665 / 20: MPC_THR_HOVER 0.5 ± 0.05.
        assert!((get("MPC_THR_HOVER") - 0.490_332_5).abs() < 1e-12);
        assert!((get("MPC_THR_HOVER") - 0.5).abs() < 0.05);
        let c = thrust_curve(&v);
        let hover = c.normalise(v.mass_kg * PX4_GRAVITY_MPS2).unwrap();
        assert!((hover.value - get("MPC_THR_HOVER")).abs() < 1e-12);
        let full = c.normalise(20.0).unwrap();
        assert!((full.value - 1.0).abs() < 1e-12);
        // The paper's vehicle holds at 0.43; a hexacopter is no SIH quad.
        let paper = Vehicle::Paper.description::<f64>();
        assert!((hover_thrust(&paper) - 3.53 * 9.80665 / 80.0415).abs() < 1e-12);
        let hexa = VehicleDescription {
            rotor_count: 6,
            ..v
        };
        assert!(matches!(
            sih_parameters(&hexa),
            Err(Px4Error::RotorCount(6))
        ));
        let weak = VehicleDescription {
            max_thrust_per_rotor_n: 2.6,
            ..v
        };
        assert!(matches!(
            sih_parameters(&weak),
            Err(Px4Error::HoverThrust(_))
        ));
        // No drag given: SIH keeps its own SIH_KDV.
        let no_drag = VehicleDescription {
            drag_n_s_per_m: None,
            ..v
        };
        let p = sih_parameters(&no_drag).unwrap();
        assert!(p.iter().all(|(k, _)| k != "SIH_KDV"), "{p:?}");
    }

    #[test]
    fn a_missing_px4_names_every_place_looked_in() {
        let e = locate(Some(Path::new("/nonexistent/px4"))).unwrap_err();
        assert_eq!(
            e.to_string(),
            "no PX4 SITL (run-sih.sh) found; looked in: /nonexistent/px4"
        );
        assert!(matches!(
            Instance::start(
                Path::new("/x"),
                10,
                Path::new("/x"),
                Path::new("/x"),
                &[],
                1
            ),
            Err(Px4Error::Instance(10))
        ));
    }
}
