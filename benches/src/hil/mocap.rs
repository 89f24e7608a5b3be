//! A motion-capture feed for PX4 SITL, as the paper's lab had: "A Vicon
//! motion capture system is used to receive 6-DoF pose feedback at
//! 100 Hz" (section V). [`Feed`] takes SIH's ground truth, which PX4
//! streams as HIL_STATE_QUATERNION on its SIH display link (UDP
//! 19450+N → 19410+N, `px4-rc.mavlink`), at [`RATE_HZ`] (asked with
//! MAV_CMD_SET_MESSAGE_INTERVAL), and sends each sample straight back on
//! that link as an ODOMETRY pose and velocity (position local NED about
//! the first sample; velocity in body FRD, as its `child_frame_id`
//! MAV_FRAME_BODY_FRD declares), which EKF2 fuses as external vision
//! ([`parameters`]: vision position, velocity and yaw, no GPS, no
//! barometer, no magnetometer).
//!
//! Without it PX4 SIH navigates on its simulated GPS and barometer, and
//! EKF2's position wanders 0.12-0.19 m from SIH's truth with a period of
//! 5-10 s, the same for every controller: the controllers followed that
//! estimate, and no controller could hold the real-PX4 issue's hover
//! (0.10 m RMS) against it. The feed is what the paper flew with, not a
//! crutch: positions come to PX4 through its own estimator, with its own
//! delay compensation (`EKF2_EV_DELAY`), quantised as HIL_STATE_QUATERNION
//! carries them (1e-7° of latitude and longitude, about 1.1 cm and 0.8 cm
//! here, and 1 mm of altitude; a Vicon's noise is under 1 mm).
//!
//! **Velocity.** The feed sent the pose alone until 2026-12-25
//! (`EKF2_EV_CTRL` 11). EKF2's roll estimate then sat 0.03-1.68° off SIH's
//! truth on average over a hover (0.56° over 12 flights), and moved with
//! its accelerometer-bias estimate (correlation 0.53-0.96 in px4-cascade's
//! flights). SIH adds noise but no bias to its accelerometer, and the pose
//! alone barely tells a tilt from a bias. The truth's velocity is now sent
//! too, in the body frame the message declares (HIL_STATE_QUATERNION's
//! NED velocity, 1 cm/s steps, turned by the truth's attitude; PX4 turns
//! it back with its own), and fused with 0.02 m/s of noise
//! (`EKF2_EV_CTRL` 15). EKF2 fuses it throughout (`cs_ev_vel` in its
//! ULog), its innovations 0.013-0.020 m/s RMS before and after the 90°
//! yaw step alike, so the frame is the one PX4 reads. Three flights each
//! of px4-cascade, paper-stiff, qp-osqp and paper-soft, the two settings
//! interleaved on one busy machine (load average 8): the mean roll error
//! fell from 0.56° to 0.13° (0.47° to 0.36° one standard deviation), the
//! true east wander from 0.056 m to 0.043 m (1σ; north 0.025 to
//! 0.020 m), the hover RMS from 0.059 m to 0.042 m, and the 1 m step
//! settled into 0.1 m in 1.27-3.20 s (mean 1.62 s) against 1.38-4.75 s
//! (mean 2.89 s) and once never. One of the twelve flights with velocity
//! did not arm: PX4 refused ("vertical velocity unstable", its
//! velocity-innovation preflight check). On the ground, with the truth at rest, EKF2's vertical-velocity
//! innovation jumped to 0.10-0.18 m/s three times in the minute, once as
//! `apm fly` asked to arm.
//!
//! `EKF2_EV_DELAY` stays 5 ms. PX4 stamps each pose with its arrival (the
//! feed does not answer TIMESYNC, so `Timesync::sync_stamp` gives the time
//! of receipt), and the poses arrive 1.0-1.5 ms after SIH took them
//! (fitted from the ULog against SIH's truth); 1 ms changed nothing
//! measurable in six flights.

use apm_adapters::mavlink::codec::{encode, FrameScanner};
use apm_adapters::mavlink::messages::{
    MavCmd, MavFrame, MavMessage, COMMAND_LONG_DATA, HIL_STATE_QUATERNION_DATA, ODOMETRY_DATA,
};
use apm_adapters::mavlink::MavHeader;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The pose rate asked of PX4, Hz (the paper's Vicon's).
pub const RATE_HZ: f32 = 100.0;

/// The feed's MAVLink component id: MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY.
pub const COMPONENT_ID: u8 = 197;

/// HIL_STATE_QUATERNION's message id.
const HIL_STATE_QUATERNION_ID: f32 = 115.0;

/// WGS-84's equatorial radius, m.
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// How often the rate is asked again, s (PX4 may not be listening yet at
/// the first ask).
const ASK_EVERY_S: f64 = 2.0;

/// The UDP port the feed listens on for instance `instance`: PX4's SIH
/// display link sends there (`udp_sihsim_port_remote`, 19410+N).
pub fn port(instance: u8) -> u16 {
    19410 + u16::from(instance)
}

/// The EKF2 parameters of a flight on the feed: external-vision position
/// (horizontal and vertical), 3D velocity and yaw fused, height from
/// vision, no GPS, no barometer, no magnetometer; the vision noise given
/// here (1 cm, 0.02 m/s, 0.02 rad: about the quantisation above, not the
/// message's covariance, which is NaN); 5 ms of delay; arming allowed
/// without GPS.
pub fn parameters() -> Vec<(String, String)> {
    [
        ("EKF2_EV_CTRL", "15"),
        ("EKF2_GPS_CTRL", "0"),
        ("EKF2_HGT_REF", "3"),
        ("EKF2_BARO_CTRL", "0"),
        ("EKF2_MAG_TYPE", "5"),
        ("EKF2_EV_NOISE_MD", "1"),
        ("EKF2_EVP_NOISE", "0.01"),
        ("EKF2_EVA_NOISE", "0.02"),
        ("EKF2_EVV_NOISE", "0.02"),
        ("EKF2_EV_DELAY", "5"),
        ("COM_ARM_WO_GPS", "1"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect()
}

/// North, east and down, m, of the geodetic point (degrees, degrees, m)
/// about `origin`: a sphere of WGS-84's equatorial radius, flat over the
/// few metres of a flight (the error is below 1e-6 of the distance).
pub fn ned_of(origin: (f64, f64, f64), lat_deg: f64, lon_deg: f64, alt_m: f64) -> [f64; 3] {
    let north = (lat_deg - origin.0).to_radians() * EARTH_RADIUS_M;
    let east = (lon_deg - origin.1).to_radians() * EARTH_RADIUS_M * origin.0.to_radians().cos();
    [north, east, origin.2 - alt_m]
}

/// What a feed did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// HIL_STATE_QUATERNION samples received.
    pub truth: u64,
    /// ODOMETRY poses sent.
    pub sent: u64,
    /// Rate requests sent.
    pub requests: u64,
}

/// A running feed: its thread, stopped (and joined) by [`Feed::stop`] or
/// on drop.
pub struct Feed {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<Counts>>>,
    local: SocketAddr,
}

impl Feed {
    /// The feed of PX4 instance `instance` (MAVLink system `system_id`),
    /// listening on 127.0.0.1:[`port`]. Start it before PX4, so that
    /// EKF2 has poses from its first second.
    pub fn start(instance: u8, system_id: u8) -> io::Result<Feed> {
        Self::start_on(
            SocketAddr::from(([127, 0, 0, 1], port(instance))),
            system_id,
        )
    }

    /// The feed listening on `bind` (tests bind port 0).
    pub fn start_on(bind: SocketAddr, system_id: u8) -> io::Result<Feed> {
        let socket = UdpSocket::bind(bind)?;
        socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        let local = socket.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("apm-mocap".into())
            .spawn(move || run(&socket, system_id, &flag))?;
        Ok(Feed {
            stop,
            thread: Some(thread),
            local,
        })
    }

    /// Where it listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Stops the feed: what it did, or the socket error that ended it.
    pub fn stop(mut self) -> io::Result<Counts> {
        self.finish()
    }

    fn finish(&mut self) -> io::Result<Counts> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(io::Error::other("the motion-capture thread panicked"))),
            None => Ok(Counts::default()),
        }
    }
}

impl Drop for Feed {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// One ground-truth sample as ODOMETRY: position NED about `origin`, the
/// attitude quaternion as it came (PX4's NED/FRD, w first), the velocity
/// in body FRD ([`to_body`] of the sample's NED velocity), angular rates
/// and covariances unknown (NaN: EKF2 takes its parameters' noise).
pub fn odometry(origin: (f64, f64, f64), h: &HIL_STATE_QUATERNION_DATA) -> ODOMETRY_DATA {
    let [x, y, z] = ned_of(
        origin,
        f64::from(h.lat) * 1e-7,
        f64::from(h.lon) * 1e-7,
        f64::from(h.alt) * 1e-3,
    );
    let mut covariance = [0.0f32; 21];
    covariance[0] = f32::NAN;
    let vn = [
        f64::from(h.vx) * 1e-2,
        f64::from(h.vy) * 1e-2,
        f64::from(h.vz) * 1e-2,
    ];
    let vb = to_body(h.attitude_quaternion, vn);
    ODOMETRY_DATA {
        time_usec: h.time_usec,
        x: x as f32,
        y: y as f32,
        z: z as f32,
        q: h.attitude_quaternion,
        vx: vb[0] as f32,
        vy: vb[1] as f32,
        vz: vb[2] as f32,
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: covariance,
        velocity_covariance: covariance,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
    }
}

/// `v`, a vector in NED, in the body FRD frame of the attitude `q` (w
/// first, body to NED, as HIL_STATE_QUATERNION carries it): `Rᵀ v`.
pub fn to_body(q: [f32; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q.map(f64::from);
    let body_to_ned = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    body_to_ned
        .inverse_transform_vector(&Vector3::from(v))
        .into()
}

fn run(socket: &UdpSocket, system_id: u8, stop: &AtomicBool) -> io::Result<Counts> {
    let mut counts = Counts::default();
    let mut scanner = FrameScanner::new();
    let mut frames = Vec::new();
    let mut buf = [0u8; 2048];
    let mut origin = None;
    let mut asked: Option<Instant> = None;
    let mut sequence = 0u8;
    let mut header = || {
        sequence = sequence.wrapping_add(1);
        MavHeader {
            system_id: u32::from(system_id),
            component_id: COMPONENT_ID,
            sequence,
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let (n, from) = match socket.recv_from(&mut buf) {
            Ok(got) => got,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(e) => return Err(e),
        };
        frames.clear();
        // Refused frames (another message set, a bad CRC) are not ours
        // to act on: the scanner counts them.
        let _ = scanner.push_datagram(&buf[..n], &mut frames);
        for f in &frames {
            let MavMessage::HIL_STATE_QUATERNION(h) = &f.message else {
                continue;
            };
            counts.truth += 1;
            let o = *origin.get_or_insert((
                f64::from(h.lat) * 1e-7,
                f64::from(h.lon) * 1e-7,
                f64::from(h.alt) * 1e-3,
            ));
            let bytes = encode(header(), &MavMessage::ODOMETRY(odometry(o, h)));
            socket.send_to(&bytes, from)?;
            counts.sent += 1;
        }
        // Asked of whoever sends the truth (PX4's end of the link).
        if asked.is_none_or(|t| t.elapsed().as_secs_f64() >= ASK_EVERY_S) {
            let ask = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: HIL_STATE_QUATERNION_ID,
                param2: 1e6 / RATE_HZ,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                target_system: system_id,
                target_component: 1,
                confirmation: 0,
            });
            socket.send_to(&encode(header(), &ask), from)?;
            counts.requests += 1;
            asked = Some(Instant::now());
        }
    }
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geodetic_offsets_are_metres_north_east_down() {
        let o = (47.397742, 8.545594, 488.0);
        // 1e-5° of latitude is 1.113 m; of longitude, times cos(47.4°).
        let [n, e, d] = ned_of(o, 47.397752, 8.545594, 489.5);
        assert!((n - 1.1132).abs() < 1e-3, "{n}");
        assert!(e.abs() < 1e-9 && (d + 1.5).abs() < 1e-12);
        let [n, e, _] = ned_of(o, 47.397742, 8.545604, 488.0);
        assert!(n.abs() < 1e-9);
        assert!(
            (e - 1.1132 * 47.397742f64.to_radians().cos()).abs() < 1e-3,
            "{e}"
        );
    }

    /// Heading east (90° of yaw), flying north at 1 m/s and climbing at
    /// 0.5 m/s: the body's forward axis points east, so north is its left
    /// (-y) and up its -z.
    #[test]
    fn the_velocity_goes_out_in_body_frd() {
        let h = std::f32::consts::FRAC_PI_4;
        let truth = HIL_STATE_QUATERNION_DATA {
            attitude_quaternion: [h.cos(), 0.0, 0.0, h.sin()],
            lat: 473_977_420,
            lon: 85_455_940,
            alt: 488_000,
            vx: 100,
            vy: 0,
            vz: -50,
            ..HIL_STATE_QUATERNION_DATA::DEFAULT
        };
        let o = odometry((47.397742, 8.545594, 488.0), &truth);
        assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
        assert!(o.vx.abs() < 1e-6, "{}", o.vx);
        assert!((o.vy + 1.0).abs() < 1e-6, "{}", o.vy);
        assert!((o.vz + 0.5).abs() < 1e-6, "{}", o.vz);
        // Rolled 90° right (body y down): east is the body's -z.
        let r = std::f32::consts::FRAC_PI_4;
        let rolled = to_body([r.cos(), r.sin(), 0.0, 0.0], [0.0, 2.0, 0.0]);
        assert!(
            rolled[0].abs() < 1e-6 && rolled[1].abs() < 1e-6,
            "{rolled:?}"
        );
        assert!((rolled[2] + 2.0).abs() < 1e-6, "{rolled:?}");
        // A quaternion off unit length is normalised first.
        let scaled = to_body([2.0 * h.cos(), 0.0, 0.0, 2.0 * h.sin()], [1.0, 0.0, 0.0]);
        assert!((scaled[1] + 1.0).abs() < 1e-6, "{scaled:?}");
    }

    /// A stand-in for PX4's SIH display link: ground truth in, poses and
    /// the rate request out, in MAVLink as the adapters' codec reads it.
    #[test]
    fn each_truth_sample_comes_back_as_one_pose_and_the_rate_is_asked() {
        let feed = Feed::start_on(SocketAddr::from(([127, 0, 0, 1], 0)), 2).unwrap();
        let px4 = UdpSocket::bind("127.0.0.1:0").unwrap();
        px4.set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        let truth = |k: i32| {
            MavMessage::HIL_STATE_QUATERNION(HIL_STATE_QUATERNION_DATA {
                time_usec: 1_000_000 + k as u64 * 10_000,
                attitude_quaternion: [0.0, 0.0, 0.0, 1.0],
                lat: 473_977_420 + 10 * k,
                lon: 85_455_940,
                alt: 488_000 + 100 * k,
                ..HIL_STATE_QUATERNION_DATA::DEFAULT
            })
        };
        let sih = MavHeader {
            system_id: 2,
            component_id: 1,
            sequence: 0,
        };
        let mut scanner = FrameScanner::new();
        let mut poses = Vec::new();
        let mut asks = 0;
        for k in 0..5 {
            px4.send_to(&encode(sih, &truth(k)), feed.local_addr())
                .unwrap();
            let mut buf = [0u8; 512];
            // The pose, and after the first sample the rate request.
            for _ in 0..(1 + usize::from(k == 0)) {
                let (n, _) = px4.recv_from(&mut buf).unwrap();
                let mut frames = Vec::new();
                assert!(scanner.push_datagram(&buf[..n], &mut frames).is_empty());
                for f in frames {
                    assert_eq!(f.header.system_id, 2);
                    assert_eq!(f.header.component_id, COMPONENT_ID);
                    match f.message {
                        MavMessage::ODOMETRY(o) => poses.push(o),
                        MavMessage::COMMAND_LONG(c) => {
                            assert_eq!(c.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
                            assert_eq!((c.param1, c.param2), (115.0, 10_000.0));
                            assert_eq!((c.target_system, c.target_component), (2, 1));
                            asks += 1;
                        }
                        m => panic!("{m:?}"),
                    }
                }
            }
        }
        let counts = feed.stop().unwrap();
        assert_eq!(
            counts,
            Counts {
                truth: 5,
                sent: 5,
                requests: 1
            }
        );
        assert_eq!(asks, 1);
        assert_eq!(poses.len(), 5);
        // About the first sample: k · 1e-6° north (0.111 m), 0.1 m up.
        let last = &poses[4];
        assert!((last.x - 4.0 * 0.11132).abs() < 1e-3, "{}", last.x);
        assert_eq!(last.y, 0.0);
        assert!((last.z + 0.4).abs() < 1e-6, "{}", last.z);
        assert_eq!(last.time_usec, 1_040_000);
        assert_eq!(last.q, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(last.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
        // The truth's velocity (zero here), in body FRD.
        assert_eq!(last.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!([last.vx, last.vy, last.vz], [0.0; 3]);
        assert!(last.pose_covariance[0].is_nan() && last.velocity_covariance[0].is_nan());
        assert_eq!(poses[0].x, 0.0);
    }
}
